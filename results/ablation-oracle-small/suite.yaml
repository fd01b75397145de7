# The ablation's oracle-4d row alone (the decoder's ceiling: it reads the ground-truth future robot
# points of the expert's run from the same seed), at the ablation's profiles: checks that the decoder
# and the action convention work, without training the world model.
name: ablation-oracle
version: 1
description: PointAction's decoder on oracle-4d inputs (the ablation's ceiling row) on seen tasks
capability: policy
tasks: [sim15/seen]
regimes: [id, ood-env]
methods:
  - {method: pointaction, label: Oracle 4D (expert future points), variant: oracle-4d, config: {variant: oracle-4d}}
episodes: 100
image_size: [64, 64]
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  ci: {tasks: [robosuite/Lift], regimes: [id], episodes: 2, demos: 6, model: tiny}
  small: {tasks: [maniskill/PickCube, maniskill/PushCube, robosuite/Lift], episodes: 10, demos: 80, model: small}
  paper: {episodes: 100, demos: 100, model: paper, image_size: [128, 128]}
