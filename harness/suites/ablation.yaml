# The decoder-input ablation (paper Table "Ablation on action decoder inputs"): one PointAction
# config per row, each trained per task on demos of the training seeds, evaluated on the seen tasks
# in ID and OOD-Env. oracle-4d (the expert's ground-truth future robot points, same seed) is the
# decoder's ceiling, not a row of the paper.
#
# Scope: per-task, not the simulation suite's protocol (train_on: sim15/seen, pretrain: corpus/sim-pretrain).
# Why: every row shares whatever scope is chosen, so the comparison the table makes (decoder inputs) does
# not depend on it; and its committed small run (results/ablation-small) and ci reference were trained
# per task, so moving it means retraining both (about 3 h and 10 min on 2 cores). Setting the two fields
# here (and bumping `version`) moves it; docs/protocol.md.
name: ablation
version: 1
train_on: per-task
description: PointAction decoder-input variants (+ the oracle-4d ceiling) on seen tasks
capability: policy
tasks: [sim15/seen]
regimes: [id, ood-env]
methods:
  - {method: pointaction, label: RGB Only, variant: rgb, config: {variant: rgb}}
  - {method: pointaction, label: RGB + XYZ (Robot Only), variant: rgb+xyz-robot, config: {variant: rgb+xyz-robot}}
  - {method: pointaction, label: XYZ Only -- Full Scene, variant: xyz-scene, config: {variant: xyz-scene}}
  - {method: pointaction, label: XYZ Only -- Robot + Scene, variant: xyz-robot+scene, config: {variant: xyz-robot+scene}}
  - {method: pointaction, label: XYZ Only -- Robot Only (post-hoc depth; stand-in for DA3), variant: xyz-robot-da3,
     config: {variant: xyz-robot-da3}}
  - {method: pointaction, label: XYZ Only -- Robot Only (Ours), variant: xyz-robot, config: {variant: xyz-robot}}
  - {method: pointaction, label: Oracle 4D (expert future points), variant: oracle-4d, config: {variant: oracle-4d}}
episodes: 100
image_size: [64, 64]
# Beside success: each episode's first chunk against the expert's on its seed (harness/episode_metrics.py),
# what guards the rows that rarely succeed at ci size.
metrics: [action_error]
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  # minutes on a 2-core CPU: one task, tiny models on 20 demos, 20 episodes a variant, enough that the
  # reference detects a collapse of any row (results/reference/ci/NOTES.md). id only: the oracle row's
  # ood-env episodes would repeat its id ones (its input is the expert's, whatever the scene looks like).
  ci: {tasks: [maniskill/PushCube], regimes: [id], episodes: 20, demos: 20, model: tiny}
  # three short seen tasks, both regimes; its wall time on 2 cores from an empty cache: README, PointAction
  small: {tasks: [maniskill/PickCube, maniskill/PushCube, robosuite/Lift], episodes: 10, demos: 80, model: small}
  # the paper's protocol: every seen task, 100 episodes per regime, paper-size models (a GPU cluster)
  paper: {episodes: 100, demos: 100, model: paper, image_size: [128, 128]}
