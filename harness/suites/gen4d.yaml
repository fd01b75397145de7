# 4D generation (paper Table "4D robot scene generation" and its OOD depth study), on held-out episodes
# of the seen tasks: each world model generates the rollout from the recording's first frame and the
# instruction, scored against the recorded RGB and pointmaps (harness/gen4d.py, harness/metrics4d.py).
# The protocol is the simulation suite's: the 4D backbone pretrained once on the corpus, post-trained on
# the seen split; every baseline trained on the same corpus and split. Regime id: the paper's table;
# ood-env (scenes of unseen appearance): the OOD depth table (generated XYZ against post-hoc depth).
name: gen4d
version: 1
description: world models x held-out episodes of the seen tasks (id, ood-env), scored against the recording
capability: world_model
tasks: [sim15/seen]
regimes: [id, ood-env]
train_on: sim15/seen
pretrain: corpus/sim-pretrain
methods:
  - {method: persistence, label: Persistence (frame 0 repeated)}
  - {method: rgb-video, label: RGB video (LVP / Wan role)}
  - {method: rgbd-joint, label: RGB-D joint (TesserAct role)}
  - {method: generic-4d, label: Generic 4D (4DNeX role)}
  - {method: cascade-depth, label: PointAction RGB + post-hoc depth (DA3 role)}
  - {method: pointaction, label: PointAction, config: {first_xyz: generated, geometry: any-camera}}
  # the first frame's XYZ given with its RGB, as rgbd-joint (TesserAct) is: the like-for-like comparison
  - {method: pointaction, label: PointAction (first XYZ given), variant: first-xyz-given,
     config: {first_xyz: given, geometry: any-camera}}
episodes: 100
image_size: [64, 64]
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  # minutes on 2 cores: the simulation ci profile's training (the same parts), 4 held-out episodes a cell
  ci: {tasks: [maniskill/PushCube], train_on: [maniskill/PushCube], episodes: 4, demos: 20, model: tiny,
       corpus_clips: 2, post_train_steps: 40}
  # the four seen tasks of the simulation small profile, 10 held-out episodes a cell, at tiny sizes with ten
  # times ci's post-training: four world models pretrained at small size would cost about 15,000 core-s
  # (results/gen4d-small/NOTES.md)
  small: {tasks: [maniskill/PickCube, maniskill/PushCube, robosuite/Lift, robosuite/Stack],
          train_on: [maniskill/PickCube, maniskill/PushCube, robosuite/Lift, robosuite/Stack],
          episodes: 10, demos: 40, model: tiny, corpus_clips: 8, post_train_steps: 400}
  paper: {episodes: 100, demos: 100, model: paper, image_size: [128, 128], corpus_clips: 1000,
          post_train_steps: 1000}
