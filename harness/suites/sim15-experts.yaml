# The task library's floor and ceiling: random and the scripted expert on all 15 sim15 tasks
# (10 seen in `id`, 5 unseen in `ood-task`). Checks every expert and every adapter end to end.
name: sim15-experts
version: 1
description: random and expert on the 15 sim15 tasks (seen in id, unseen in ood-task)
capability: policy
tasks: [sim15/seen, sim15/unseen]
regimes: [id, ood-task]
methods:
  - {method: random, label: Random}
  - {method: expert, label: Expert (scripted)}
episodes: 20
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  ci: {episodes: 2}
  small: {episodes: 20}
  paper: {episodes: 100}
