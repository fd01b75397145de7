# The ablation's oracle-4d row (the decoder reading the ground-truth future robot points of the
# expert's run from the same seed) at the small profile's budget, on four seen tasks and twice the
# ablation's held-out seeds: the issue asks for >= 80 % on at least three seen tasks, and 10 seeds
# per regime cannot tell 80 % from 65 % (README, PointAction). PullCube's expert, like PushCube's
# and PickCube's, fits in one 49-step chunk (98 simulator steps).
name: ablation-oracle-wide
version: 1
description: PointAction's decoder on oracle-4d inputs on four seen tasks, 20 + 20 held-out seeds each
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
  ci: {tasks: [maniskill/PullCube], regimes: [id], episodes: 2, demos: 6, model: tiny}
  small: {tasks: [maniskill/PickCube, maniskill/PushCube, maniskill/PullCube, robosuite/Lift], episodes: 20,
          demos: 80, model: small}
