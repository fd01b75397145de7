# The pretraining corpus, in the roles of DROID and BridgeData V2 (docs/protocol.md): RGB + XYZ video
# of tasks that no sim15 suite evaluates, recorded with the two pretraining arms (Panda and Sawyer).
# Failed expert runs are kept as video (the Sawyer's bin runs mostly fail: its reach). No actions.
name: sim-pretrain
version: 1
description: ManiSkill and robosuite scenes outside sim15, Panda and Sawyer, scripted-expert video
clips: 8
seed_start: 500000
sources:
  - {task: maniskill/PlaceSphere}
  - {task: maniskill/StackPyramid}
  - {task: maniskill/PlugCharger}
  - {task: robosuite/PickPlaceMilk}
  - {task: robosuite/PickPlaceMilk@sawyer}
