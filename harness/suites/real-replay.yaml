# Cross-embodiment transfer (paper Table "real-world"): arms unseen in pretraining -- XArm7 in the xArm7's
# role, Kinova3 in YAM's -- on robosuite tasks. The 4D backbone is the one pretrained on the corpus (Panda
# and Sawyer only), post-trained briefly on each task of the new arm (the paper: 500 steps), the decoder
# and the baselines trained from scratch on N demos a task (the paper: 50 for xArm7, 20 for YAM).
# Regime id: closed-loop episodes in the simulator from test seeds (object poses randomised by the seed);
# regime replay: offline, each method's first chunk from the first frame of a recorded held-out episode
# of that arm, against what the recording did (harness/replay.py). A lab with recordings in LeRobot v3
# layout names them per task in `replay_data` and gets the same offline numbers on them; operator trial
# logs (CSV) go in with `harness ingest-trials`, and `harness tables` renders the real-world table from them.
name: real-replay
version: 1
description: unseen arms (XArm7, Kinova3) after brief post-training; simulated episodes and offline replay
capability: policy
tasks: [embodiment/xarm7, embodiment/kinova3]
regimes: [id, replay]
pretrain: corpus/sim-pretrain
methods:
  - {method: pointaction, label: PointAction, config: {first_xyz: generated, geometry: any-camera}}
  - {method: pi-like, label: pi-like}
  - {method: groot-like, label: groot-like}
  - {method: random, label: Random}
  - {method: expert, label: Expert (scripted)}
episodes: 100
image_size: [64, 64]
metrics: [action_error]
seeds: {train_start: 0, test_start: 100000}
default_profile: small
profiles:
  # minutes on 2 cores: one task an arm, the simulation ci's tiny backbone (the same pretrained part); 6
  # episodes a cell: groot-like's 50 % at ci size is then guarded by its pooled test (results/reference/ci/NOTES.md)
  ci: {tasks: [robosuite/Lift@xarm7, robosuite/Lift@kinova3], episodes: 6, demos: 10, model: tiny,
       corpus_clips: 2, post_train_steps: 40}
  # two tasks an arm at tiny sizes, with more demos, episodes and post-training than ci; the backbone is the
  # one gen4d's small profile pretrains (the same corpus and config) (results/real-replay-small/NOTES.md)
  small: {tasks: [robosuite/Lift@xarm7, robosuite/Stack@xarm7, robosuite/Lift@kinova3, robosuite/Stack@kinova3],
          episodes: 10, demos: 20, model: tiny, corpus_clips: 8, post_train_steps: 200}
  paper: {episodes: 100, demos: 50, model: paper, image_size: [128, 128], corpus_clips: 1000,
          post_train_steps: 500}
