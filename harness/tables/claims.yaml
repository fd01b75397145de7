# Claims in the paper's prose and captions that restate or derive from table numbers.
# `harness audit` recomputes each from the tables rendered from a results set (default: the paper's)
# and reports it as consistent or not. A ref is [table, *key] with the key of that table's values:
#   simulation: [regime, method]                 per_task: [row, method, regime]
#   realworld:  [arm, method, column]            ablation: [variant, regime]
#   gen4d / ood_depth: [method, metric]
# ops: value (ref), diff (a - b), ratio_range (a / each of bs within claimed [lo, hi]),
#      bold_all (every cell of `method` in `table` is marked best), is_min (ref is the smallest of refs),
#      granularity (value x n rollouts is a whole number of successes).
# Tolerance: half a unit of the claimed number's last digit, unless `tol` is given.

- id: sim-id-value
  where: "Results, Robotic Simulation Evaluation"
  text: "PointAction attains the highest absolute success in both the ID (47.7%) ..."
  op: value
  ref: [simulation, id, pointaction]
  claimed: 47.7
- id: sim-env-value
  where: "Results, Robotic Simulation Evaluation"
  text: "... and OOD-Env (44.1%) regimes on the 10 seen tasks"
  op: value
  ref: [simulation, ood-env, pointaction]
  claimed: 44.1
- id: sim-best-id-env
  where: "Results, Robotic Simulation Evaluation"
  text: "attains the highest absolute success in both the ID and OOD-Env regimes"
  op: bold_all
  table: simulation
  method: pointaction
  claimed: true
- id: margin-cosmos-id
  where: "Results, Robotic Simulation Evaluation"
  text: "outperforming the strongest baseline Cosmos Policy by +2.5% (ID)"
  op: diff
  a: [simulation, id, pointaction]
  b: [simulation, id, cosmos-policy]
  claimed: 2.5
- id: margin-cosmos-env
  where: "Results, Robotic Simulation Evaluation"
  text: "outperforming the strongest baseline Cosmos Policy by ... /+1.2% (OOD-Env)"
  op: diff
  a: [simulation, ood-env, pointaction]
  b: [simulation, ood-env, cosmos-policy]
  claimed: 1.2
- id: margin-gr00t-id
  where: "Results, Robotic Simulation Evaluation"
  text: "the VLA baselines by larger margins (+4.1% ... over GR00T N1.7) (ID)"
  op: diff
  a: [simulation, id, pointaction]
  b: [simulation, id, gr00t-n1.7]
  claimed: 4.1
- id: margin-gr00t-env
  where: "Results, Robotic Simulation Evaluation"
  text: "(... /+6.5% over GR00T N1.7) (OOD-Env)"
  op: diff
  a: [simulation, ood-env, pointaction]
  b: [simulation, ood-env, gr00t-n1.7]
  claimed: 6.5
- id: drop-gr00t
  where: "Results, Robotic Simulation Evaluation"
  text: "GR00T N1.7 degrades severely under environment shift (-6.0%)"
  op: diff
  a: [simulation, ood-env, gr00t-n1.7]
  b: [simulation, id, gr00t-n1.7]
  claimed: -6.0
- id: drop-ours
  where: "Results, Robotic Simulation Evaluation"
  text: "PointAction's drop (-3.6%) is moderate"
  op: diff
  a: [simulation, ood-env, pointaction]
  b: [simulation, id, pointaction]
  claimed: -3.6
- id: ood-task-ours
  where: "Results, Zero-shot generalization"
  text: "PointAction reaches 17.0% average success"
  op: value
  ref: [simulation, ood-task, pointaction]
  claimed: 17.0
- id: ood-task-ratio-vla
  where: "Results, Zero-shot generalization"
  text: "roughly 2-2.5x the VLA baselines (GR00T N1.7: 8.6%; pi0.5: 6.9%)"
  op: ratio_range
  a: [simulation, ood-task, pointaction]
  bs: [[simulation, ood-task, gr00t-n1.7], [simulation, ood-task, pi0.5]]
  claimed: [2.0, 2.5]
  tol: 0.05
- id: ood-task-gr00t
  where: "Results, Zero-shot generalization"
  text: "GR00T N1.7: 8.6%"
  op: value
  ref: [simulation, ood-task, gr00t-n1.7]
  claimed: 8.6
- id: ood-task-pi05
  where: "Results, Zero-shot generalization"
  text: "pi0.5: 6.9%"
  op: value
  ref: [simulation, ood-task, pi0.5]
  claimed: 6.9
- id: ood-task-vpp
  where: "Results, Zero-shot generalization"
  text: "VPP: 7.4%"
  op: value
  ref: [simulation, ood-task, vpp]
  claimed: 7.4
- id: ood-task-cosmos
  where: "Results, Zero-shot generalization"
  text: "Cosmos Policy: 14.0%"
  op: value
  ref: [simulation, ood-task, cosmos-policy]
  claimed: 14.0
- id: xarm-avg-ours
  where: "Results, Cross-Embodiment Real-World Deployment"
  text: "on xArm7 it reaches 43.0% average ..."
  op: value
  ref: [realworld, xArm7, pointaction, Avg.]
  claimed: 43.0
- id: xarm-avg-pi05
  where: "Results, Cross-Embodiment Real-World Deployment"
  text: "... versus pi0.5's 22.7%"
  op: value
  ref: [realworld, xArm7, pi0.5, Avg.]
  claimed: 22.7
- id: real-best-everywhere
  where: "Results, Cross-Embodiment Real-World Deployment"
  text: "PointAction outperforms recent VLAs on every task and arm"
  op: bold_all
  table: realworld
  method: pointaction
  claimed: true
- id: ablation-rgb
  where: "Results, Ablation (Modality)"
  text: "Replacing the XYZ pointmaps with RGB pixels alone ... from 47.7% to 25.1% ID success"
  op: value
  ref: [ablation, rgb, id]
  claimed: 25.1
- id: ablation-ours-id
  where: "Results, Ablation (Modality)"
  text: "... from 47.7% ..."
  op: value
  ref: [ablation, xyz-robot, id]
  claimed: 47.7
- id: ablation-rgb-largest-drop
  where: "Results, Ablation (Modality)"
  text: "Replacing the XYZ pointmaps with RGB pixels alone causes the largest drop"
  op: is_min
  ref: [ablation, rgb, id]
  refs: [[ablation, rgb, id], [ablation, rgb+xyz-robot, id], [ablation, xyz-scene, id],
         [ablation, xyz-robot+scene, id], [ablation, xyz-robot-da3, id], [ablation, xyz-robot, id]]
  claimed: true
- id: ablation-rgb-xyz
  where: "Results, Ablation (Modality)"
  text: "Concatenating RGB on top of XYZ (Robot Only) also degrades performance (37.2% ID)"
  op: value
  ref: [ablation, rgb+xyz-robot, id]
  claimed: 37.2
- id: ablation-full-scene
  where: "Results, Ablation (Point source)"
  text: "feeding the full scene's points with a single point encoder performs the worst (27.1% ID)"
  op: value
  ref: [ablation, xyz-scene, id]
  claimed: 27.1
- id: ablation-full-scene-worst
  where: "Results, Ablation (Point source)"
  text: "Among XYZ-only variants ... the full scene performs the worst"
  op: is_min
  ref: [ablation, xyz-scene, id]
  refs: [[ablation, xyz-scene, id], [ablation, xyz-robot+scene, id], [ablation, xyz-robot-da3, id],
         [ablation, xyz-robot, id]]
  claimed: true
- id: ablation-robot-scene
  where: "Results, Ablation (Point source)"
  text: "augmenting robot points with scene points ... recovers most of the performance (40.3% ID)"
  op: value
  ref: [ablation, xyz-robot+scene, id]
  claimed: 40.3
- id: ablation-ours-env
  where: "Results, Ablation (Point source)"
  text: "masking to the robot surface gives the best results (47.7% ID, 44.1% OOD-Env)"
  op: value
  ref: [ablation, xyz-robot, ood-env]
  claimed: 44.1
- id: ablation-da3
  where: "Results, Ablation (Point source)"
  text: "Substituting ... DepthAnything-V3 depth estimated post-hoc ... drops ID success to 28.4%"
  op: value
  ref: [ablation, xyz-robot-da3, id]
  claimed: 28.4
- id: ablation-ours-equals-main
  where: "Results, Ablation vs. Table simulation"
  text: "the ablation's Ours row (47.7 ID) is the main result"
  op: diff
  a: [ablation, xyz-robot, id]
  b: [simulation, id, pointaction]
  claimed: 0.0
- id: ablation-rollouts
  where: "Table ablation, caption"
  text: "Each configuration is evaluated 100 times with randomized initial states (RGB Only: 25.1%)"
  op: granularity
  ref: [ablation, rgb, id]
  n: 100
  claimed: true
- id: gen4d-best-everywhere
  where: "Results, 4D Generation Quality"
  text: "PointAction outperforms all baselines on both visual (RGB) and geometric (3D) metrics"
  op: bold_all
  table: gen4d
  method: pointaction
  claimed: true
- id: ood-depth-best-everywhere
  where: "Appendix, Out-of-Distribution Depth Reconstruction"
  text: "Our joint generation achieves the strongest performance on every metric"
  op: bold_all
  table: ood_depth
  method: pointaction
  claimed: true
- id: sim-rollouts-pi05-ood-task
  where: "Table simulation, caption"
  text: "Numbers are averaged over 100 rollouts per (method, task, regime) cell (pi0.5 OOD-Task: 6.9% over 5 tasks)"
  op: granularity
  ref: [simulation, ood-task, pi0.5]
  n: 500
  claimed: true
- id: sim-rollouts-gr00t-ood-task
  where: "Table simulation, caption"
  text: "Numbers are averaged over 100 rollouts per (method, task, regime) cell (GR00T N1.7 OOD-Task: 8.6%)"
  op: granularity
  ref: [simulation, ood-task, gr00t-n1.7]
  n: 500
  claimed: true
# "This appendix provides the full per-task numerical breakdown that supports the averages in
# Table simulation": each breakdown column's average should equal the main table's number.
- {id: breakdown-vpp-id, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown supports the main-table averages (VPP, ID)",
   op: diff, a: [per_task, Seen-task Avg., vpp, id], b: [simulation, id, vpp], claimed: 0.0}
- {id: breakdown-cosmos-id, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown supports the main-table averages (Cosmos Policy, ID)",
   op: diff, a: [per_task, Seen-task Avg., cosmos-policy, id], b: [simulation, id, cosmos-policy], claimed: 0.0}
- {id: breakdown-ours-ood-task, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown supports the main-table averages (PointAction, OOD-Task)",
   op: diff, a: [per_task, Unseen-task Avg., pointaction, ood-task], b: [simulation, ood-task, pointaction], claimed: 0.0}
- {id: breakdown-gr00t-id, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (GR00T N1.5 column) supports the main-table average (GR00T N1.7, ID)",
   op: diff, a: [per_task, Seen-task Avg., gr00t-n1.5, id], b: [simulation, id, gr00t-n1.7], claimed: 0.0}
- {id: breakdown-gr00t-env, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (GR00T N1.5 column) supports the main-table average (GR00T N1.7, OOD-Env)",
   op: diff, a: [per_task, Seen-task Avg., gr00t-n1.5, ood-env], b: [simulation, ood-env, gr00t-n1.7], claimed: 0.0}
- {id: breakdown-gr00t-task, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (GR00T N1.5 column) supports the main-table average (GR00T N1.7, OOD-Task)",
   op: diff, a: [per_task, Unseen-task Avg., gr00t-n1.5, ood-task], b: [simulation, ood-task, gr00t-n1.7], claimed: 0.0}
- {id: breakdown-pi-id, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (pi0 column) supports the main-table average (pi0.5, ID)",
   op: diff, a: [per_task, Seen-task Avg., pi0, id], b: [simulation, id, pi0.5], claimed: 0.0}
- {id: breakdown-pi-env, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (pi0 column) supports the main-table average (pi0.5, OOD-Env)",
   op: diff, a: [per_task, Seen-task Avg., pi0, ood-env], b: [simulation, ood-env, pi0.5], claimed: 0.0}
- {id: breakdown-pi-task, where: "Appendix, Per-Task Success Rates", text: "per-task breakdown (pi0 column) supports the main-table average (pi0.5, OOD-Task)",
   op: diff, a: [per_task, Unseen-task Avg., pi0, ood-task], b: [simulation, ood-task, pi0.5], claimed: 0.0}
