"""`pointaction`: the paper's method behind the harness API, with the decoder-input ablation as
variants of one config.

A policy plans a 49-step ee_pose chunk from the newest observation: the video-to-point model
generates 49 RGB + XYZ frames, the robot is found in them (learned segmenter, standing in for SAM
3), its points are sampled (FPS) and the decoder turns them into actions. Open loop (the paper)
executes one chunk and then holds its last pose; closed loop (`replan_every: K`) plans again from
the newest observation every K chunk steps.

Variants (the ablation's rows) change only the decoder's input and where it comes from:
    rgb               generated RGB frames
    rgb+xyz-robot     generated RGB + generated robot points
    xyz-scene         generated XYZ, every pixel
    xyz-robot+scene   generated robot points and scene points, two encoders
    xyz-robot-da3     robot points from a monocular depth network run on the generated RGB
                      (trained here on simulator RGB-D: a stand-in for Depth-Anything-3)
    xyz-robot         generated robot points (the paper's method)
    oracle-4d         the ground-truth future robot points of the expert's run from the same seed:
                      the decoder's ceiling, not a method
Training (per task, on demos of the training seeds): the decoder on ground-truth inputs of the
demos, the world model in two stages, the segmenter and the depth network on the demos' frames.
Parts several variants share are trained once (content-addressed under the run's components/).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from harness.api import POLICY, WORLD_MODEL, ActionChunk, Method, Observation, Rollout4D, TaskSpec
from harness.training import CACHE_VERSION
from harness.units import OMIT_AT_DEFAULT, short_hash
from methods.common.device import device_name, resolve_device
from methods.common.low_precision import resolve_precision
from methods.pointaction import action_space
from tasks.control import EE_CONTROL, STEPS_PER_CHUNK_STEP
from tasks.importers import PAPER_FRAMES


@dataclass(frozen=True)
class Variant:
    inputs: tuple[str, ...]
    source: str = "generated"  # "generated" | "oracle"
    depth: str = "model"  # "model": the 4D model's own XYZ | "posthoc": depth network on generated RGB


VARIANTS = {
    "rgb": Variant(("rgb",)),
    "rgb+xyz-robot": Variant(("rgb", "robot")),
    "xyz-scene": Variant(("scene",)),
    "xyz-robot+scene": Variant(("robot", "scene")),
    "xyz-robot-da3": Variant(("robot",), depth="posthoc"),
    "xyz-robot": Variant(("robot",)),
    "oracle-4d": Variant(("robot",), source="oracle"),
}

# The world-model settings a pretrained Wan folder takes (PointActionConfig.pretrained) over the budget's,
# besides what its parts require (world_model.PRETRAINED_REQUIRES): frames referenced to nothing, the
# transformer at its own size, and no stage 1 (the checkpoint is the RGB-pretrained model, LVP's role).
PRETRAINED_WORLD = dict(xyz_reference="first", dit="", rgb_steps=0)

# Component sizes and training budgets per profile size.
BUDGETS = {
    "tiny": dict(decoder=dict(preset="tiny", steps=300, batch=8, lr=1e-3),
                 world=dict(preset="tiny", codec_steps=60, rgb_steps=40, joint_steps=40, spatial_factor=8,
                            latent_channels=16),
                 segmenter=dict(preset="tiny", steps=80), depth=dict(preset="tiny", steps=80)),
    # Budgets sized for the ablation's small profile (3 tasks x 7 variants) on 2 cores. The decoder's
    # precision grows with the examples it has encoded (PickCube, oracle inputs, 80 demos, 30 held-out
    # seeds): 1200 steps of 8 x 64 points 20/30, 1800 23/30, 2400 25/30; 2400 steps of 4 (as many
    # examples as 1200 x 8) 20/30, so steps alone do not do it. 32 points per frame did as well as 64
    # (2400 steps: 25/30, and 25/30 on the next 30 seeds) at half the encoder's cost, and a half-width
    # CNN for the RGB inputs pays for the rest: 2400 steps cost about 1.2x what 1200 did. Noise draws
    # per encoded example: 2 (1 draw: 21/30 at 2400 steps, 23/30 at 3600; at 1200 steps 4 draws 21/30).
    # The ablation's oracle row (10 + 10 held-out seeds per task) at 1800 steps: 9 + 9 on each of PickCube,
    # PushCube and Lift, as at 2400 (version 9's run), for 3/4 of the decoders' time; 1200 steps of 16
    # examples with 1 draw (about half the time) fell to 7 + 7 on PickCube and 6 + 6 on Lift.
    # The decoders multiply in bfloat16 (train_dtype; methods/common/low_precision.py): a step 1.18-1.58x
    # faster on one core (benchmarks/decoder_precision.py); the oracle row 9 + 9, 9 + 9, 8 + 8 on PickCube,
    # PushCube, Lift (float32: 9 + 9 each), and on Lift's next 30 held-out seeds (100010-39, id) 19/30
    # against float32's 18/30.
    # Beyond the suite's 10 seeds that row was weaker: 20 + 20 held-out seeds (results/ablation-oracle-small-
    # wide, float32) PickCube 13 + 13, Lift 14 + 14 of 20. The decoder underfits (decoded positions against
    # the expert's on its own training demos: PickCube 1.00 cm, Lift 2.04 cm; on Lift the hand is a few
    # pixels, 0-1 of 32 FPS points within 6 cm of the grip site). Robot-point decoders on the same demos, one
    # key changed, oracle on seeds 100000-39 (id), PickCube / Lift: 1800 steps of 32 points 28 / 25 of 40,
    # 2400 steps 32 / 28, 3600 steps 35 / 28, 128 points 30 of 40 on Lift, 2400 steps of 128 points 33 / 34,
    # 3600 steps of 128 points 39 / 37. Averaging 8 samples or starting DDIM from zero noise did not reduce
    # the error (a bias, not spread), nor did a Fourier encoding of the points. Version 14 takes 2400 steps
    # of 128 points for every decoder (the rows share one budget): float32 on one AVX2 core a robot-point
    # step is 163 -> 271 ms and an RGB step 422 ms either way; 3600 steps would cost half as much again.
    # The world model samples without text guidance: one instruction per task leaves CFG nothing to
    # steer by but its own noise (PickCube, 5 held-out seeds: Chamfer-L1 0.021 at 2.5, 0.019 at 1).
    # Its recipe (README, "The world model"): an L1 light codec of 32 channels, 600 steps, background
    # snap 0.3; XYZ coded from the demos' median scene; latents centred per position; the tiny DiT
    # predicting the clean latent, 1600 + 1600 steps at lr 1e-3. 20 held-out runs, Chamfer-L1 / AbsRel:
    # Lift 0.0067 / 0.039 and PushCube 0.0110 / 0.137, persistence 0.0079 / 0.082 and 0.0126 / 0.148.
    # colour_snap 0.15 chosen on other held-out seeds (100500-19; version 9's models, Chamfer-L1 / AbsRel,
    # without -> with): Lift 0.0068 / 0.042 -> 0.0063 / 0.054, PushCube 0.0106 / 0.133 -> 0.0102 / 0.131,
    # PickCube 0.0126 / 0.238 -> 0.0105 / 0.218; persistence 0.0078 / 0.083, 0.0123 / 0.142, 0.0112 / 0.199.
    # 0.3 was worse on PushCube (0.0116) and Lift (0.0069), 0.1 about the same as 0.15.
    # Shorter world-model training, to bring the run under an hour, costs the 4D scores (version 10's
    # demos, 20 held-out seeds 100000-19, Chamfer-L1 / AbsRel; this budget PickCube 0.0112 / 0.249,
    # PushCube 0.0108 / 0.143; persistence 0.0121 / 0.231 and 0.0126 / 0.148): 1000 + 1000 DiT steps
    # PickCube 0.0115 / 0.239, PushCube 0.0110 / 0.156 (AbsRel past persistence's); the same with a
    # 400-step codec PickCube 0.0117 / 0.242, PushCube 0.0112 / 0.146, Lift 0.0067 / 0.054 (0.0064 / 0.054).
    # Later XYZ frames coded as log depth ratios to the median scene (xyz_coding "log-depth", version 11)
    # rather than companded per-axis changes: held-out seeds 100500-19, the same demos and recipe,
    # Chamfer-L1 / AbsRel, changes -> log depth: Lift 0.0063 / 0.054 -> 0.0056 / 0.053, PushCube
    # 0.0104 / 0.144 -> 0.0106 / 0.127, PickCube 0.0106 / 0.221 -> 0.0106 / 0.215; persistence 0.0078 /
    # 0.083, 0.0123 / 0.142, 0.0112 / 0.199. PickCube's codec round trip 0.0082 / 0.153 -> 0.0075 / 0.146.
    # The DiT stages multiply in bfloat16 too (dit_train_dtype, version 13): 20 held-out seeds 100000-19,
    # Chamfer-L1 / AbsRel, float32 -> bfloat16: Lift 0.0056 / 0.052 -> 0.0058 / 0.052, PushCube 0.0106 /
    # 0.137 -> 0.0105 / 0.139, PickCube 0.0114 / 0.243 -> 0.0114 / 0.245 (persistence 0.0079 / 0.082,
    # 0.0126 / 0.148, 0.0121 / 0.231); the stages' time in the ablation run 7-10 % less.
    # Those precisions are "auto" (low_precision.resolve_precision): bfloat16 where the CPU has oneDNN's
    # bfloat16 kernels (AVX-512 / AMX, as the machines of the runs above had: bfloat16 was faster there),
    # float32 where it has not (AVX2 only: there bfloat16 made the small decoders' step 5.8-8.7x slower,
    # the codec's 13x). Resolved before a part's cache key is made, so the key and made_from.json name
    # the precision a part was trained in.
    "small": dict(decoder=dict(preset="small", steps=2400, batch=8, n_points=128, lr=1e-3, noise_draws=2,
                               point_widths=[32, 64, 128], frame_width=16, train_dtype="auto"),
                  world=dict(preset="small", spatial_factor=8, latent_channels=16, cfg_scale=1.0,
                             codec_channels=32, codec_steps=600, codec_loss="l1", codec_train_dtype="auto",
                             dit_train_dtype="auto",
                             background_snap=0.3, colour_snap=0.15, xyz_coding="log-depth",
                             xyz_reference="scene", latent_stats="position", dit_prediction="sample",
                             dit="tiny", rgb_steps=1600, joint_steps=1600, lr=1e-3),
                  segmenter=dict(preset="small", steps=200), depth=dict(preset="small", steps=200)),
    "paper": dict(decoder=dict(preset="paper", steps=100_000, batch=128),
                  world=dict(preset="paper", spatial_factor=8, latent_channels=16),
                  segmenter=dict(preset="paper", steps=20_000), depth=dict(preset="paper", steps=20_000)),
}


@dataclass(frozen=True)
class PointActionConfig:
    model: str = "tiny"  # component sizes and budgets: tiny | small | paper
    variant: str = "xyz-robot"
    demos: int = 8  # demos per task (the suite profile's `demos`)
    replan_every: int = 0  # 0: open loop, one chunk (the paper); K: plan again every K chunk steps
    hold_rows: int = 10  # after an open-loop chunk: rows of its last pose per further call
    frames: int = PAPER_FRAMES
    stride: int = STEPS_PER_CHUNK_STEP
    segmenter: str = "learned"  # "learned" (stand-in for SAM 3) | "sam3" (where its weights exist)
    text_encoder: str = "hashed"
    # A diffusers-format Wan 2.1 / LVP folder to fine-tune the world model from (WorldModelConfig.pretrained,
    # with PRETRAINED_REQUIRES' and PRETRAINED_WORLD's settings); "": the world model is built and trained
    # here. At "" it is left out of unit ids, which stay what they were before the field existed.
    pretrained: str = field(default="", metadata={OMIT_AT_DEFAULT: True})

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            import difflib

            near = difflib.get_close_matches(self.variant, list(VARIANTS), n=1)
            raise ValueError(f"pointaction variant {self.variant!r} is unknown"
                             + (f"; did you mean {near[0]!r}?" if near else "") + f" (variants: {list(VARIANTS)})")
        if self.model not in BUDGETS:
            raise ValueError(f"pointaction model {self.model!r}: choose one of {sorted(BUDGETS)}")
        if self.replan_every < 0 or self.replan_every > self.frames:
            raise ValueError(f"replan_every {self.replan_every}: 0 (open loop) or 1..{self.frames} chunk steps")
        if self.segmenter not in ("learned", "sam3"):
            raise ValueError(f"segmenter {self.segmenter!r}: 'learned' or 'sam3'")
        if self.pretrained and not Path(self.pretrained).is_dir():
            raise ValueError(f"pointaction pretrained {self.pretrained!r}: no such folder; give a diffusers-format "
                             "Wan 2.1 / LVP folder (transformer/, vae/), or '' to train the world model here")


class PointActionMethod(Method):
    name = "pointaction"
    Config = PointActionConfig
    capabilities = frozenset({POLICY, WORLD_MODEL})
    needs_images = True
    needs_training = True
    # 2: decoder actions scaled to [-1, 1] by their range (DDIM clips there); 3: decoder jitter 0.01,
    # world model codes XYZ as mu-law companded changes from the first frame; 4: decoder EMA weights and
    # noise draws, demos settle past success (harness.training.CACHE_VERSION 2); 5: small budget 2 noise
    # draws and no text guidance; 6: small decoders 2400 steps, 32 points, half-width RGB CNN; 7: small
    # world model on the L1 codec, scene-referenced XYZ, per-position latent stats, clean-latent tiny DiT;
    # 8: the small codec trains in bfloat16 (PickCube, 600 steps: final L1 0.0207 vs 0.0206 in float32,
    # 302 s vs 579 s) and skips frame 0's padding copies inside the network; 9: the world model's weights
    # are made after seeding (their init had depended on what the worker drew before), fused AdamW for
    # the decoder and the DiT stages; 10: small decoders 1800 steps, small world model's colour_snap 0.15;
    # 11: the small world model codes later XYZ frames as log depth ratios to the scene (xyz_coding "log-depth");
    # 12: small decoders train with bfloat16 matrix products (methods/common/low_precision.py);
    # 13: so do the small world model's DiT stages (dit_train_dtype); 14: small decoders 2400 steps of
    # 128 FPS points a frame (the oracle row above 80 % beyond the suite's seeds).
    version = 14

    def __init__(self, config: PointActionConfig | None = None) -> None:
        super().__init__(config)
        self.parts: dict = {}
        self.rollout_cache: Path | None = None
        self.shadow: dict = {}  # the oracle's rendered copies of tasks (simulators, not episode state)

    @property
    def variant(self) -> Variant:
        return VARIANTS[self.config.variant]

    @classmethod
    def unsupported_reason(cls, task_cls: type) -> str | None:
        if getattr(task_cls, "expert", None) is None:
            return "no scripted expert to record training demos from"
        return None

    # -- training --------------------------------------------------------------------------
    def fit(self, request) -> dict:
        from tasks.chunks import shared_demo_chunks

        cfg, v = self.config, self.variant
        budget = BUDGETS[cfg.model]
        timings: dict = {}
        loaded: list = []
        device = resolve_device()  # $POINTACTION_DEVICE (methods/common/device.py)
        # A part built on a GPU is another part (its rounding differs): keyed apart. CPU keys unchanged.
        on_device = {} if device.type == "cpu" else {"device": device.type}

        def clips() -> list[dict]:
            # Read on first need only: most of a suite's units find every part they need already
            # built (by another variant or worker); a process reads a task's demos once (shared_demo_chunks).
            if not loaded:
                t0 = time.perf_counter()
                loaded.append(shared_demo_chunks(request.demos, cfg.frames, cfg.stride))
                timings["load_demos_s"] = round(time.perf_counter() - t0, 2)
            return loaded[0]

        instruction = _instruction(request.demos)
        demos_id = Path(request.demos).name
        paths = {}

        def part(kind: str, spec: dict, build, extra: dict | None = None) -> Path:
            # The method's version is in the key: parts made by older code are never reused.
            key = short_hash({"kind": kind, "spec": spec, "demos": demos_id, "seed": request.seed,
                              "cache": CACHE_VERSION, "version": self.version, **on_device, **(extra or {})}, 12)
            folder = Path(request.cache) / f"{kind}-{key}"
            from harness.training import atomic_dir  # noqa: I001

            if not folder.exists():
                def build_with_provenance(d: Path) -> None:
                    # Called only if this process builds it (another worker may have, meanwhile).
                    t = time.perf_counter()
                    request.log(f"[pointaction {request.task}] training {kind} ({spec})")
                    build(d)
                    timings[f"{kind}_s"] = round(time.perf_counter() - t, 2)
                    (d / "made_from.json").write_text(json.dumps(
                        {"kind": kind, "spec": spec, "task": request.task, "demos": str(request.demos),
                         "seed": request.seed, "device": device_name(device), "train_s": timings[f"{kind}_s"]},
                        indent=2))

                atomic_dir(folder, build_with_provenance)
            paths[kind] = str(folder.resolve())
            return folder

        dec_spec = resolved_precisions({**budget["decoder"], "inputs": list(v.inputs), "frames": cfg.frames,
                                        "stride": cfg.stride})
        part("decoder", dec_spec, lambda d: _train_decoder(
            shared_demo_chunks(request.demos, cfg.frames + dec_spec.get("shifts", 0), cfg.stride)
            if dec_spec.get("shifts") else clips(), dec_spec, request.seed, d, request.log, device))
        if v.source == "generated":
            wspec = resolved_precisions({**budget["world"], "text_encoder": cfg.text_encoder})
            base = {}
            if cfg.pretrained:
                from methods.pointaction.world_model import PRETRAINED_REQUIRES, pretrained_fingerprint

                wspec = {**wspec, **PRETRAINED_REQUIRES, **PRETRAINED_WORLD,
                         "pretrained": str(Path(cfg.pretrained).resolve())}
                base = {"pretrained_fingerprint": pretrained_fingerprint(wspec["pretrained"])}  # the folder's content
            part("world", wspec, lambda d: _train_world(clips(), instruction, wspec, request.seed, d, request.log,
                                                        device), base)
            if "robot" in v.inputs and cfg.segmenter == "learned":
                part("segmenter", budget["segmenter"],
                     lambda d: _train_segmenter(clips(), budget["segmenter"], request.seed, d, request.log, device))
            if v.depth == "posthoc":
                part("depth", budget["depth"], lambda d: _train_depth(clips(), budget["depth"], request.seed, d,
                                                                       request.log, device))
        Path(request.out).mkdir(parents=True, exist_ok=True)
        (Path(request.out) / "components.json").write_text(json.dumps(
            {"variant": cfg.variant, "parts": paths, "instruction": instruction}, indent=2))
        return timings

    def load(self, directory: Path) -> None:
        from methods.pointaction.decoder import load_decoder

        meta = json.loads((Path(directory) / "components.json").read_text())
        parts = meta["parts"]
        device = resolve_device()
        self.parts = {"decoder": load_decoder(Path(parts["decoder"])).to(device)}
        if "world" in parts:
            from methods.pointaction.world_model import PointWorldModel

            self.parts["world"] = PointWorldModel.load(Path(parts["world"])).to(device)
            self.rollout_cache = Path(parts["world"]) / "rollouts"
        if "segmenter" in parts:
            from methods.pointaction.segmenter import LearnedSegmenter

            self.parts["segmenter"] = LearnedSegmenter.load(Path(parts["segmenter"])).to(device)
        elif self.config.segmenter == "sam3" and self.variant.source == "generated":
            from methods.pointaction.segmenter import SAM3Segmenter

            self.parts["segmenter"] = SAM3Segmenter()
        if "depth" in parts:
            from methods.pointaction.depth_net import LearnedDepth

            self.parts["depth"] = LearnedDepth.load(Path(parts["depth"])).to(device)

    # -- acting ----------------------------------------------------------------------------
    def policy(self, task: TaskSpec, seed: int):
        if "decoder" not in self.parts:
            raise RuntimeError("pointaction has no trained parts: run it through a suite with `demos`, "
                               "or call load(checkpoint) first")
        return PointActionPolicy(self, task, seed)

    def world_model(self):
        if "world" not in self.parts:
            raise RuntimeError(f"variant {self.config.variant!r} has no world model (the oracle reads the expert)")
        return _WorldModelView(self)

    def generate(self, obs: Observation, instruction: str, seed: int) -> dict:
        """The 4D rollout from `obs` (cached on disk by its inputs: every variant of a run that shares
        the world model shares the rollout of a seed)."""
        wm = self.parts["world"]
        key = hashlib.sha256(obs.rgb.tobytes() + np.nan_to_num(obs.xyz).tobytes()
                             + f"{instruction}|{seed}|{self.config.frames}".encode()).hexdigest()[:24]
        path = self.rollout_cache / f"{key}.npz" if self.rollout_cache else None
        if path is not None and path.is_file():
            with np.load(path) as z:
                return {"rgb": z["rgb"], "xyz": z["xyz"], "gen_s": 0.0, "cached": True}
        t = time.perf_counter()
        rgb, xyz = wm.generate(obs.rgb, obs.xyz, instruction, self.config.frames, seed, camera=obs.camera)
        out = {"rgb": rgb, "xyz": xyz, "gen_s": time.perf_counter() - t, "cached": False}
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
            np.savez(tmp, rgb=rgb, xyz=xyz)
            os.replace(tmp, path)  # atomic: parallel workers may write the same key
        return out

    def oracle_frames(self, task: TaskSpec, seed: int, start: int, image_size) -> dict:
        from harness.catalog import TASKS
        from tasks.base import TaskOptions
        from tasks.chunks import expert_chunk

        key = (task.name, tuple(image_size))
        if key not in self.shadow:
            cls = TASKS.get(task.name)
            # Geometry does not depend on the appearance regime (tests/test_regimes.py), so the
            # task's first regime serves every regime.
            self.shadow[key] = cls(TaskOptions(render=True, image_size=tuple(image_size), regime=cls.regimes[0]))
        return expert_chunk(self.shadow[key], seed, self.config.frames, self.config.stride, start=start)


class _WorldModelView:
    def __init__(self, method: PointActionMethod) -> None:
        self.method = method

    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D:
        out = self.method.generate(obs, instruction, seed)
        return Rollout4D(rgb=out["rgb"][:horizon], xyz=out["xyz"][:horizon])


class PointActionPolicy:
    """Per-episode state: the chunk plan and counters; the trained parts are read-only."""

    def __init__(self, method: PointActionMethod, task: TaskSpec, seed: int) -> None:
        self.m, self.task, self.seed = method, task, seed
        self.cfg = method.config
        self.plans, self.rows_done, self.last = 0, 0, None
        self.info = {"gen_s": 0.0, "segment_s": 0.0, "depth_s": 0.0, "decode_s": 0.0, "oracle_s": 0.0,
                     "empty_mask_frames": 0, "cached_rollouts": 0}

    def reset(self, obs: Observation) -> None:
        if obs.rgb is None:
            raise ValueError("pointaction needs rendered observations (rgb, xyz, camera)")

    def act(self, obs: Observation) -> ActionChunk:
        k = self.cfg.replan_every
        dt = self.task.control_dt * self.cfg.stride
        if self.last is not None and k == 0:
            return ActionChunk(np.repeat(self.last[-1:], self.cfg.hold_rows, 0), EE_CONTROL, dt)
        rows = self._plan(obs)
        rows = rows[:k] if k else rows
        self.last = rows
        self.rows_done += len(rows)
        return ActionChunk(rows, EE_CONTROL, dt)

    def _plan(self, obs: Observation) -> np.ndarray:
        from methods.pointaction.decoder import frame_inputs, sample_actions, schedulers

        m, v = self.m, self.m.variant
        decoder = m.parts["decoder"]
        t = time.perf_counter()
        if v.source == "oracle":
            frames = m.oracle_frames(self.task, self.seed, self.rows_done * self.cfg.stride, obs.rgb.shape[:2])
            self.info["oracle_s"] += time.perf_counter() - t
        else:
            gen = m.generate(obs, self.task.instruction, self.seed * 1000 + self.plans)
            self.info["gen_s"] += gen["gen_s"]
            self.info["cached_rollouts"] += int(gen["cached"])
            frames = {"rgb": gen["rgb"], "xyz": gen["xyz"]}
            if v.depth == "posthoc":
                from tasks.pointmaps import depth_to_xyz

                t = time.perf_counter()
                depth = m.parts["depth"].predict(gen["rgb"])
                frames["xyz"] = np.stack([depth_to_xyz(d, obs.camera) for d in depth])
                self.info["depth_s"] += time.perf_counter() - t
            if "robot" in v.inputs:
                t = time.perf_counter()
                frames["robot_mask"] = m.parts["segmenter"].segment(gen["rgb"])
                self.info["segment_s"] += time.perf_counter() - t
                self.info["empty_mask_frames"] += int((~frames["robot_mask"].any((1, 2))).sum())
        t = time.perf_counter()
        feeds = frame_inputs(frames, v.inputs, decoder.cfg.n_points, seed=self.seed)
        feeds = {k: torch.as_tensor(x)[None] for k, x in feeds.items()}
        _, ddim = schedulers(decoder.cfg)
        state = torch.as_tensor(np.asarray(obs.proprio, np.float32))[None]
        out = sample_actions(decoder, ddim, feeds, state, torch.Generator().manual_seed(self.seed * 1000 + self.plans))
        self.info["decode_s"] += time.perf_counter() - t
        self.plans += 1
        return action_space.from_decoder(out[0].numpy())

    def episode_info(self) -> dict:
        return {**{k: round(v, 3) if isinstance(v, float) else v for k, v in self.info.items()}, "plans": self.plans}


# -- training helpers (one per part; each writes its checkpoint into the folder it is given) ----------
def _instruction(demos: Path) -> str:
    import pandas as pd

    return str(pd.read_parquet(Path(demos) / "meta" / "tasks.parquet").index[0])


def _train_decoder(clips: list[dict], spec: dict, seed: int, folder: Path, log,
                   device: torch.device = torch.device("cpu")) -> None:
    """`clips` are `spec["frames"] + spec.get("shifts", 0)` chunk steps long: with shifts, training
    draws windows of each demo that start up to `shifts` chunk steps in."""
    from methods.pointaction.decoder import (DecoderConfig, PointActionDecoder, frame_inputs, save_decoder,
                                             train_decoder)

    state_dim = clips[0]["state"].shape[-1]
    # Every budget key that names a DecoderConfig field overrides the preset (those set here excepted).
    fixed = {"inputs", "action_dim", "state_dim", "chunk"}
    tuned = {f.name for f in fields(DecoderConfig)} - fixed
    cfg = DecoderConfig.preset(spec["preset"], inputs=tuple(spec["inputs"]), action_dim=action_space.DIM,
                               state_dim=state_dim, chunk=spec["frames"],
                               **{k: v for k, v in spec.items() if k in tuned})
    windowed = spec.get("shifts", 0) > 0
    data: dict[str, list] = {"actions": [], "state": []}
    for c in clips:
        data["actions"].append(action_space.to_decoder(c["ee_pose"]))
        data["state"].append(c["state"] if windowed else c["state"][0])
        for k, x in frame_inputs(c, cfg.inputs, cfg.n_points, seed=seed + c["episode_index"] * 1000).items():
            data.setdefault(k, []).append(x)
    data = {k: np.stack(v).astype(np.float32) for k, v in data.items()}
    torch.manual_seed(seed)
    model = PointActionDecoder(cfg)
    t = time.perf_counter()
    losses = train_decoder(model, data, spec["steps"], spec["batch"], seed, device=device)
    log(f"  decoder {cfg.inputs}: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params, {spec['steps']} "
        f"steps, loss {np.mean(losses[:20]):.3f} -> {np.mean(losses[-20:]):.3f}, {time.perf_counter() - t:.0f} s")
    save_decoder(model, folder)


# Budget keys that name a training precision (DecoderConfig.train_dtype, WorldModelConfig's two).
PRECISION_KEYS = ("train_dtype", "codec_train_dtype", "dit_train_dtype")


def resolved_precisions(spec: dict) -> dict:
    """A part's budget with "auto" precisions resolved for this CPU. On a CPU with bfloat16 kernels the
    small budget's spec (hence its parts' cache keys) is what it was before "auto" existed."""
    return {k: resolve_precision(v, k) if k in PRECISION_KEYS else v for k, v in spec.items()}


def _train_world(clips: list[dict], instruction: str, spec: dict, seed: int, folder: Path, log,
                 device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.world_model import PointWorldModel, WorldModelConfig

    over = {k: v for k, v in spec.items() if k != "preset"}
    # Seeded before the weights are made: otherwise their init is whatever a worker drew before.
    torch.manual_seed(seed)
    wm = PointWorldModel(WorldModelConfig.preset(spec["preset"], **over)).to(device)
    rgb = np.stack([c["rgb"] for c in clips])
    xyz = np.stack([c["xyz"] for c in clips])
    wm.fit(rgb, xyz, [instruction] * len(clips), seed=seed, log=log,
           cam2world=np.stack([c["cam2world"] for c in clips]))
    wm.save(folder)


def _train_segmenter(clips: list[dict], spec: dict, seed: int, folder: Path, log,
                     device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.segmenter import LearnedSegmenter, SegmenterConfig

    torch.manual_seed(seed)
    seg = LearnedSegmenter(SegmenterConfig.preset(spec["preset"])).to(device)
    rgb = np.concatenate([c["rgb"] for c in clips])
    masks = np.concatenate([c["robot_mask"] for c in clips])
    losses = seg.fit(rgb, masks, steps=spec["steps"], seed=seed)
    log(f"  segmenter: {len(rgb)} frames, loss {losses[0]:.3f} -> {np.mean(losses[-10:]):.3f}")
    seg.save(folder)


def _train_depth(clips: list[dict], spec: dict, seed: int, folder: Path, log,
                 device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.depth_net import DepthNetConfig, LearnedDepth

    torch.manual_seed(seed)
    net = LearnedDepth(DepthNetConfig.preset(spec["preset"])).to(device)
    rgb = np.concatenate([c["rgb"] for c in clips])
    depth = np.concatenate([np.where(c["valid"], _depth_of(c), 0.0) for c in clips]).astype(np.float32)
    losses = net.fit(rgb, depth, steps=spec["steps"], seed=seed)
    log(f"  depth network: {len(rgb)} frames, loss {losses[0]:.3f} -> {np.mean(losses[-10:]):.3f}")
    net.save(folder)


def _depth_of(clip: dict) -> np.ndarray:
    """Depth along the optical axis from a clip's world XYZ and its camera."""
    w2c = np.linalg.inv(clip["cam2world"])
    cam = np.nan_to_num(clip["xyz"]) @ w2c[:3, :3].T + w2c[:3, 3]
    return cam[..., 2]

