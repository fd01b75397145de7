# The example method beside the floor and the ceiling on ManiSkill PushCube:
#   harness run --suite docs/examples/mean_chunk/suite.yaml --profile ci
name: mean-chunk-example
version: 1
capability: policy
tasks: [maniskill/PushCube]
regimes: [id]
methods:
  - {method: random, label: Random}
  - {method: mean-chunk, label: Mean demo chunk}
  - {method: expert, label: Expert (scripted)}
episodes: 10
image_size: [64, 64]
seeds: {train_start: 0, test_start: 100000}
profiles:
  ci: {episodes: 2, demos: 2}
  small: {episodes: 10, demos: 20}
