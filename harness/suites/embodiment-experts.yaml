# Scripted experts and random on the other arms: Sawyer (pretraining), XArm7 and Kinova3 (unseen in
# pretraining; the paper's xArm7 and YAM roles), three tasks each.
name: embodiment-experts
version: 1
description: random and expert on Sawyer, XArm7 and Kinova3 (three robosuite tasks each)
capability: policy
tasks: [embodiments]
regimes: [id, ood-task]
methods:
  - {method: random, label: Random}
  - {method: expert, label: Expert (scripted)}
episodes: 20
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  ci: {episodes: 1}
  small: {episodes: 20}
  paper: {episodes: 100}
