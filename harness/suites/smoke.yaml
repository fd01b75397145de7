# The smoke suite: the floor (random) and ceiling (scripted expert) on one task per simulator.
# It proves the whole path: a method acting in a real simulator, episodes logged, a table printed.
name: smoke
version: 1
description: random and expert on ManiSkill3 PickCube and robosuite Lift
capability: policy
tasks: [maniskill/PickCube, robosuite/Lift]
regimes: [id]
methods:
  - {method: random, label: Random}
  - {method: expert, label: Expert (scripted)}
episodes: 10
seeds: {train_start: 0, test_start: 100000}   # disjoint from any training seeds
default_profile: small
profiles:
  ci: {episodes: 5}      # 5/5 -> 0/5 is a significant drop even after Holm over 4 cells
  small: {episodes: 10}
  paper: {episodes: 100}
