# The scripted expert on the example task:
#   harness run --suite docs/examples/mean_chunk/lift_high_suite.yaml --profile ci
name: lift-high-example
version: 1
capability: policy
tasks: [mylab/LiftHigh]
regimes: [id]
methods:
  - {method: expert, label: Expert (scripted)}
episodes: 5
seeds: {train_start: 0, test_start: 100000}
profiles:
  ci: {episodes: 1}
  small: {episodes: 5}
