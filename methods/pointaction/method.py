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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from harness.core.api import (EE_CONTROL, PAPER_FRAMES, POLICY, STEPS_PER_CHUNK_STEP, WORLD_MODEL, ActionChunk, Episode,
                               Method, Observation, Policy, Resources, Rollout4D, TaskInfo, TaskSpec, TrainRequest, WorldModel)
from harness.core.identity import OMIT_AT_DEFAULT, config_dict
from methods.common.device import device_name, resolve_device
from methods.pointaction import action_space
from methods.pointaction.budgets import BUDGETS, LOGGED_BEFORE_IDS_HAD_BUDGETS, Budget
from methods.pointaction.decoder import DecoderConfig
from methods.pointaction.depth_net import DepthNetConfig
from methods.pointaction.segmenter import SegmenterConfig
from methods.pointaction.world_model import WorldModelConfig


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
# besides what its parts require (PRETRAINED_REQUIRES): frames referenced to nothing, the transformer at
# its own size, and no stage 1 (the checkpoint is the RGB-pretrained model, LVP's role).
PRETRAINED_WORLD = dict(xyz_reference="first", dit="", rgb_steps=0)

# PointActionConfig.geometry: the world-model settings each choice overrides in the budget's.
GEOMETRIES = {"budget": {}, "any-camera": dict(xyz_coding="change", xyz_reference="first", background_snap=0.0,
                                               colour_snap_depth=0.0)}

@dataclass(frozen=True)
class PointActionConfig:
    model: str = "tiny"  # the parts' sizes and training budget: tiny | small | paper (budgets.BUDGETS)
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
    # Under a suite's `pretrain:` corpus: the pretrained backbone's steps on the training set (stage 2's
    # objective; the paper's 1,000 on the seen split). 0: used as pretrained. Ignored without a corpus.
    post_train_steps: int = field(default=0, metadata={OMIT_AT_DEFAULT: True})
    # How the world model codes XYZ: "budget" (the size's own coding) or "any-camera" (changes measured from
    # each clip's own first frame, nothing snapped onto one camera's background: what a training set or
    # corpus recorded by several cameras needs; the tiny and paper budgets already code so). GEOMETRIES.
    geometry: str = field(default="budget", metadata={OMIT_AT_DEFAULT: True})
    # What the world model generates from: "given" (the first RGB frame and the simulator's first-frame
    # XYZ) or "generated" (the first RGB frame alone, the paper's input; needs geometry "any-camera").
    # The simulation suite sets the paper's; "given" is the default that older runs were made with.
    first_xyz: str = field(default="given", metadata={OMIT_AT_DEFAULT: True})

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
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"pointaction geometry {self.geometry!r}: choose one of {list(GEOMETRIES)}")
        if self.first_xyz not in ("given", "generated"):
            raise ValueError(f"pointaction first_xyz {self.first_xyz!r}: 'given' or 'generated'")
        if self.post_train_steps < 0:
            raise ValueError(f"pointaction post_train_steps {self.post_train_steps}: 0 or more")
        if self.pretrained and not Path(self.pretrained).is_dir():
            raise ValueError(f"pointaction pretrained {self.pretrained!r}: no such folder; give a diffusers-format "
                             "Wan 2.1 / LVP folder (transformer/, vae/), or '' to train the world model here")


class PointActionMethod(Method):
    name = "pointaction"
    Config = PointActionConfig
    capabilities = frozenset({POLICY, WORLD_MODEL})
    needs_images = True
    needs_training = True
    # What each version changed: CHANGELOG.md ("PointAction method versions").
    version = 14
    paper_key = "pointaction"
    # On a GPU run (POINTACTION_DEVICE=cuda) a fit holds a whole GPU; an episode's policy shares one four ways.
    resources = Resources(gpus=0.25, train_gpus=1.0)
    # A subclass that is a world model only (the 4D baselines, methods/gen4d/): no decoder, no segmenter.
    world_only: ClassVar[bool] = False

    def __init__(self, config: PointActionConfig | None = None) -> None:
        super().__init__(config)
        self.parts: dict = {}
        self.rollout_cache: Path | None = None

    @property
    def variant(self) -> Variant:
        return VARIANTS[self.config.variant]

    @property
    def budget(self) -> Budget:
        return BUDGETS[self.config.model]

    def identity(self) -> dict:
        # The budget the size names is part of what a unit is, except where results were logged before it
        # was (budgets.LOGGED_BEFORE_IDS_HAD_BUDGETS): their ids stay what they were.
        fingerprint = self.budget.fingerprint()
        return {} if LOGGED_BEFORE_IDS_HAD_BUDGETS.get(self.config.model) == fingerprint else {"budget": fingerprint}

    def cost_hints(self, image_size: tuple[int, int]) -> dict[str, float]:
        """FLOPs from the budget's sizes (6 x parameters x tokens a training sample, 2 x a forward pass: the DiT
        over its 4D latents, the codec's convolutions, the decoder over its frames): an estimate for
        `harness plan` (harness/cost.py), not a measurement."""
        from methods.common.video_model import PRESETS

        b, w = self.budget, self.budget.world
        dit = PRESETS[w.dit or w.model]
        width = dit["heads"] * dit["head_dim"]
        dit_params = dit["layers"] * (8.0 * width * width + 2.0 * width * dit["ffn_dim"])
        latent_frames = (PAPER_FRAMES - 1) // 4 + 1
        tokens = 2 * latent_frames * (image_size[0] // w.spatial_factor) * (image_size[1] // w.spatial_factor)
        d = b.decoder
        dec_params = d.depth * 12.0 * d.hidden * d.hidden
        world_train = 6.0 * dit_params * tokens * w.batch * (w.rgb_steps + w.joint_steps)
        dec_train = 6.0 * dec_params * PAPER_FRAMES * b.decoder_steps * b.decoder_batch
        # The codec: about eight 3x3 convolutions at codec_channels over every pixel of a clip.
        codec_train = 6.0 * 72.0 * w.codec_channels ** 2 * image_size[0] * image_size[1] * PAPER_FRAMES * w.batch * w.codec_steps
        cfg_passes = 2 if w.cfg_scale != 1.0 else 1
        world_eval = 2.0 * dit_params * tokens * w.sample_steps * cfg_passes
        steps = (w.codec_steps + w.rgb_steps + w.joint_steps + b.decoder_steps + b.segmenter_steps + b.depth_steps)
        return {"params": dit_params + dec_params, "train": world_train + codec_train + dec_train,
                "train_steps": float(steps), "eval": world_eval + 2.0 * dec_params * PAPER_FRAMES * d.infer_steps,
                "eval_calls": float(w.sample_steps * cfg_passes + d.infer_steps)}

    @classmethod
    def unsupported_reason(cls, task: TaskInfo) -> str | None:
        return None if task.has_expert else "no scripted expert to record training demos from"

    def config_problems(self) -> list[str]:
        if self.variant.source == "generated":
            try:  # the world model this config trains, checked before any demo is recorded
                replace(self.budget.world, first_xyz=self.config.first_xyz, **GEOMETRIES[self.config.geometry])
            except ValueError as e:
                return [f"model {self.config.model!r} with first_xyz {self.config.first_xyz!r} and geometry "
                        f"{self.config.geometry!r}: {e}"]
        if self.config.segmenter == "sam3" and self.variant.source == "generated" and "robot" in self.variant.inputs:
            from methods.pointaction.segmenter import SAM3Segmenter

            why = SAM3Segmenter.unavailable_reason()
            if why:
                return [f"segmenter 'sam3': {why}; or use segmenter 'learned' (the stand-in for SAM 3)"]
        return []

    def uses_privileged(self) -> bool:
        return self.variant.source == "oracle"  # the oracle reads the expert's future (Episode.privileged)

    # -- training --------------------------------------------------------------------------
    def fit(self, request: TrainRequest) -> dict:
        cfg, v = self.config, self.variant
        budget = self.budget.for_this_machine()  # "auto" precisions resolved before parts are keyed
        timings: dict = {}
        loaded: list = []
        device = resolve_device()  # $POINTACTION_DEVICE (methods/common/device.py)
        # A part built on a GPU is another part (its rounding differs): keyed apart. CPU keys unchanged.
        on_device = {} if device.type == "cpu" else {"device": device.type}

        def clips() -> list[dict]:
            # Read on first need only: most of a suite's units find every part they need already
            # built (by another variant or worker); a process reads a task's demos once.
            if not loaded:
                t0 = time.perf_counter()
                loaded.append(request.demos.chunks(cfg.frames, cfg.stride))
                timings["load_demos_s"] = round(time.perf_counter() - t0, 2)
            return loaded[0]

        def instructions() -> list[str]:
            # A multi-task set's chunks carry their task's instruction; a per-task set has one.
            return [c.get("instruction") or request.demos.instruction for c in clips()]

        paths = {}

        def part(kind: str, spec: dict, build, extra: dict | None = None, on_demos: bool = True) -> Path:
            # The method's version is in the key: parts made by older code are never reused. A part not
            # made from the demos (the corpus-pretrained backbone) leaves them out: every training set shares it.
            key = {"spec": spec, **({"demos": request.demos.key} if on_demos else {}), "seed": request.seed,
                   "version": self.version, **on_device, **(extra or {})}

            def build_with_provenance(d: Path) -> None:
                # Called only if this process builds it (another worker may have, meanwhile).
                t = time.perf_counter()
                # The spec itself goes to made_from.json: a log line of it is hundreds of characters.
                request.log(f"[pointaction {request.task}] training {kind} -> {d.name.removesuffix('.partial')}")
                build(d)
                timings[f"{kind}_s"] = round(time.perf_counter() - t, 2)
                made_from = ({"task": request.task, "demos": str(request.demos.path)} if on_demos
                             else {"corpus": (extra or {}).get("corpus")})
                (d / "made_from.json").write_text(json.dumps(
                    {"kind": kind, "spec": spec, **made_from,
                     "seed": request.seed, "device": device_name(device), "train_s": timings[f"{kind}_s"]},
                    indent=2))

            folder = request.parts.get_or_build(kind, key, build_with_provenance)
            paths[kind] = str(folder)
            return folder

        decoder = replace(budget.decoder, inputs=v.inputs, chunk=cfg.frames)
        shifts = budget.decoder_shifts
        if not self.world_only:
            part("decoder", {"decoder": config_dict(decoder), "steps": budget.decoder_steps,
                             "batch": budget.decoder_batch, "stride": cfg.stride, "shifts": shifts},
                 lambda d: _train_decoder(request.demos.chunks(cfg.frames + shifts, cfg.stride) if shifts else clips(),
                                          decoder, budget, request.seed, d, request.log, device))
        if v.source == "generated":
            world = self.world_spec(replace(budget.world, text_encoder=cfg.text_encoder, first_xyz=cfg.first_xyz,
                                            **GEOMETRIES[cfg.geometry]))
            base = {}
            if cfg.pretrained:
                from methods.pointaction.pretrained import PRETRAINED_REQUIRES, pretrained_fingerprint

                world = replace(world, **PRETRAINED_REQUIRES, **PRETRAINED_WORLD,
                                pretrained=str(Path(cfg.pretrained).resolve()))
                base = {"pretrained_fingerprint": pretrained_fingerprint(world.pretrained)}  # the folder's content
            corpus = request.pretrain
            if corpus is None:
                part("world", config_dict(world), lambda d: _train_world(clips(), instructions(), world, request.seed,
                                                                         d, request.log, device), base)
            else:
                # Pretrained once per (corpus, config), whatever the training set; then post-trained on the set.
                def pretrain(d: Path) -> None:
                    films = corpus.clips(cfg.frames, cfg.stride)
                    request.log(f"[pointaction] pretraining the 4D backbone on corpus {corpus.name}: {len(films)} "
                                f"clips of {len({c['source'].split('#')[0] for c in films})} sources")
                    _train_world(films, [c["instruction"] for c in films], world, request.seed, d, request.log, device)

                pre = part("world-pretrain", config_dict(world), pretrain, {**base, "corpus": corpus.key},
                           on_demos=False)
                paths["world-pretrain"] = str(pre)
                if cfg.post_train_steps:
                    part("world", config_dict(world), lambda d: self.post_train_world(
                        pre, clips(), instructions(), cfg.post_train_steps, request.seed, d, request.log, device),
                        {**base, "pretrained_part": pre.name, "post_train_steps": cfg.post_train_steps,
                         **self.post_train_key()})
                else:
                    paths["world"] = str(pre)
            if "robot" in v.inputs and cfg.segmenter == "learned" and not self.world_only:
                part("segmenter", {"segmenter": config_dict(budget.segmenter), "steps": budget.segmenter_steps},
                     lambda d: _train_segmenter(clips(), budget.segmenter, budget.segmenter_steps, request.seed, d,
                                                request.log, device))
            if v.depth == "posthoc":
                part("depth", {"depth": config_dict(budget.depth), "steps": budget.depth_steps},
                     lambda d: _train_depth(clips(), budget.depth, budget.depth_steps, request.seed, d, request.log,
                                            device))
        Path(request.out).mkdir(parents=True, exist_ok=True)
        tasks = list(request.demos.tasks) or [request.task]
        (Path(request.out) / "components.json").write_text(json.dumps(
            {"variant": cfg.variant, "parts": paths, "trained_on": tasks,
             "corpus": None if request.pretrain is None else request.pretrain.key}, indent=2))
        return timings

    def world_spec(self, world: WorldModelConfig) -> WorldModelConfig:
        """The world model this method trains, from the budget's (a 4D baseline changes it)."""
        return world

    def post_train_key(self) -> dict:
        """What tells this method's post-training apart in the part's key ({}: PointAction's own)."""
        return {}

    def post_train_world(self, pretrained: Path, clips: list[dict], instructions: list[str], steps: int, seed: int,
                         folder: Path, log, device: torch.device) -> None:
        """Post-train the corpus-pretrained world model on the training set (a 4D baseline changes how)."""
        _post_train_world(pretrained, clips, instructions, steps, seed, folder, log, device)

    def load(self, directory: Path) -> None:
        from methods.pointaction.decoder import load_decoder

        meta = json.loads((Path(directory) / "components.json").read_text())
        parts = meta["parts"]
        device = resolve_device()
        self.parts = {"decoder": load_decoder(Path(parts["decoder"])).to(device)} if "decoder" in parts else {}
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
    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        if "decoder" not in self.parts:
            raise RuntimeError("pointaction has no trained parts: run it through a suite with `demos`, "
                               "or call load(checkpoint) first")
        if self.variant.source == "oracle" and episode.privileged is None:
            raise ValueError("variant 'oracle-4d' reads the expert's future through Episode.privileged, "
                             "which this caller did not give")
        return PointActionPolicy(self, task, episode)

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


class _WorldModelView(WorldModel):
    def __init__(self, method: PointActionMethod) -> None:
        self.method = method

    def generate(self, obs: Observation, instruction: str, horizon: int, seed: int) -> Rollout4D:
        out = self.method.generate(obs, instruction, seed)
        return Rollout4D(rgb=out["rgb"][:horizon], xyz=out["xyz"][:horizon])


class PointActionPolicy(Policy):
    """Per-episode state: the chunk plan and counters; the trained parts are read-only."""

    def __init__(self, method: PointActionMethod, task: TaskSpec, episode: Episode) -> None:
        self.m, self.task, self.seed, self.privileged = method, task, episode.seed, episode.privileged
        self.cfg = method.config
        self.plans, self.rows_done, self.last = 0, 0, None
        self.first_plan: Rollout4D | None = None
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
            frames = self.privileged.expert_future(self.rows_done * self.cfg.stride, self.cfg.frames, self.cfg.stride)
            self.info["oracle_s"] += time.perf_counter() - t
        else:
            gen = m.generate(obs, self.task.instruction, self.seed * 1000 + self.plans)
            self.info["gen_s"] += gen["gen_s"]
            self.info["cached_rollouts"] += int(gen["cached"])
            frames = {"rgb": gen["rgb"], "xyz": gen["xyz"]}
            if v.depth == "posthoc":
                from harness.core.geometry import depth_to_xyz

                t = time.perf_counter()
                depth = m.parts["depth"].predict(gen["rgb"])
                frames["xyz"] = np.stack([depth_to_xyz(d, obs.camera) for d in depth])
                self.info["depth_s"] += time.perf_counter() - t
            if "robot" in v.inputs:
                t = time.perf_counter()
                frames["robot_mask"] = m.parts["segmenter"].segment(gen["rgb"])
                self.info["segment_s"] += time.perf_counter() - t
                self.info["empty_mask_frames"] += int((~frames["robot_mask"].any((1, 2))).sum())
        if self.plans == 0:  # what `--record` shows: the rollout the first chunk was decoded from
            self.first_plan = Rollout4D(rgb=frames["rgb"], xyz=frames["xyz"], robot_mask=frames.get("robot_mask"))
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

    def recording(self) -> Rollout4D | None:
        return self.first_plan


# -- training helpers (one per part; each writes its checkpoint into the folder it is given) ----------
def _train_decoder(clips: list[dict], cfg: DecoderConfig, budget: Budget, seed: int, folder: Path, log,
                   device: torch.device = torch.device("cpu")) -> None:
    """`clips` are `cfg.chunk + budget.decoder_shifts` chunk steps long: with shifts, training draws
    windows of each demo that start up to that many chunk steps in."""
    from methods.pointaction.decoder import PointActionDecoder, decoder_dataset, save_decoder, train_decoder

    cfg = replace(cfg, action_dim=action_space.DIM, state_dim=clips[0]["state"].shape[-1])
    data = decoder_dataset(clips, cfg.inputs, cfg.n_points, seed, windowed=budget.decoder_shifts > 0)
    torch.manual_seed(seed)
    model = PointActionDecoder(cfg)
    t = time.perf_counter()
    steps = budget.decoder_steps
    losses = train_decoder(model, data, steps, budget.decoder_batch, seed, device=device)
    log(f"  decoder {cfg.inputs}: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params, {steps} "
        f"steps, loss {np.mean(losses[:20]):.3f} -> {np.mean(losses[-20:]):.3f}, {time.perf_counter() - t:.0f} s")
    save_decoder(model, folder)


def _train_world(clips: list[dict], instructions: list[str], cfg: WorldModelConfig, seed: int, folder: Path, log,
                 device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.world_model import PointWorldModel

    _check_cameras(cfg, clips)
    # Seeded before the weights are made: otherwise their init is whatever a worker drew before.
    torch.manual_seed(seed)
    wm = PointWorldModel(cfg).to(device)
    rgb = np.stack([c["rgb"] for c in clips])
    xyz = np.stack([c["xyz"] for c in clips])
    wm.fit(rgb, xyz, list(instructions), seed=seed, log=log, cam2world=np.stack([c["cam2world"] for c in clips]))
    wm.save(folder)


def _post_train_world(pretrained: Path, clips: list[dict], instructions: list[str], steps: int, seed: int,
                      folder: Path, log, device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.world_model import PointWorldModel

    wm = PointWorldModel.load(pretrained).to(device)
    _check_cameras(wm.cfg, clips)
    wm.post_train(np.stack([c["rgb"] for c in clips]), np.stack([c["xyz"] for c in clips]), list(instructions),
                  steps, seed=seed, log=log, cam2world=np.stack([c["cam2world"] for c in clips]))
    wm.save(folder)


# Codings that measure from one fixed camera (its centre, or its median scene).
_ONE_CAMERA = ("ray-depth", "log-depth")


def _check_cameras(cfg: WorldModelConfig, clips: list[dict]) -> None:
    """Clips from several cameras (a multi-task set, a corpus) need a coding that measures from each clip's
    own first frame: say which setting gives one, rather than fail deep in the coding."""
    if cfg.xyz_coding not in _ONE_CAMERA and cfg.xyz_reference != "scene":
        return
    centres = np.stack([np.asarray(c["cam2world"], np.float64)[:3, 3] for c in clips])
    spread = float(np.abs(centres - centres[0]).max())
    if spread > 1e-4:
        raise ValueError(f"the world model's xyz_coding {cfg.xyz_coding!r} / xyz_reference {cfg.xyz_reference!r} "
                         f"measures from one fixed camera, but these {len(clips)} clips come from cameras up to "
                         f"{spread:.2f} m apart (several tasks or a corpus); set the pointaction config "
                         "`geometry: any-camera`")


def _train_segmenter(clips: list[dict], cfg: SegmenterConfig, steps: int, seed: int, folder: Path, log,
                     device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.segmenter import LearnedSegmenter

    torch.manual_seed(seed)
    seg = LearnedSegmenter(cfg).to(device)
    rgb = np.concatenate([c["rgb"] for c in clips])
    masks = np.concatenate([c["robot_mask"] for c in clips])
    losses = seg.fit(rgb, masks, steps=steps, seed=seed)
    log(f"  segmenter: {len(rgb)} frames, loss {losses[0]:.3f} -> {np.mean(losses[-10:]):.3f}")
    seg.save(folder)


def _train_depth(clips: list[dict], cfg: DepthNetConfig, steps: int, seed: int, folder: Path, log,
                 device: torch.device = torch.device("cpu")) -> None:
    from methods.pointaction.depth_net import LearnedDepth

    torch.manual_seed(seed)
    net = LearnedDepth(cfg).to(device)
    rgb = np.concatenate([c["rgb"] for c in clips])
    depth = np.concatenate([np.where(c["valid"], _depth_of(c), 0.0) for c in clips]).astype(np.float32)
    losses = net.fit(rgb, depth, steps=steps, seed=seed)
    log(f"  depth network: {len(rgb)} frames, loss {losses[0]:.3f} -> {np.mean(losses[-10:]):.3f}")
    net.save(folder)


def _depth_of(clip: dict) -> np.ndarray:
    """Depth along the optical axis from a clip's world XYZ and its camera."""
    w2c = np.linalg.inv(clip["cam2world"])
    cam = np.nan_to_num(clip["xyz"]) @ w2c[:3, :3].T + w2c[:3, 3]
    return cam[..., 2]

