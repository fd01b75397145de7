"""What the two stand-ins share behind the method API: their Config, fitting through the parts cache,
checkpoints, and the per-episode policy.

One fit per training set: a multi-task set (the protocol's seen split) trains one network for all its
tasks, each window conditioned on its own task's instruction; an unseen task is acted on zero-shot
from its instruction. The trained network is a part (content-addressed by what trains it: the size's
network and training budget, the demos, the seed, the method's version), so the configs that differ
only in how they act (`execute`, `flow_steps`) share it. A policy plans a `horizon`-row ee_pose chunk
from the newest observation, runs its first `execute` rows, then plans again.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from harness.core.api import (EE_CONTROL, POLICY, STEPS_PER_CHUNK_STEP, ActionChunk, Episode, Method, Observation,
                               Policy, Resources, TaskInfo, TaskSpec, TrainRequest)
from harness.core.identity import config_dict
from methods.common.checkpoint import load_weights, read_config, save_checkpoint
from methods.common.device import device_name, resolve_device
from methods.vla.actions import pad_state, rot6d_to_ee
from methods.vla.budgets import Budget
from methods.vla.data import windows_from_chunks
from methods.vla.encoders import resize_images, to_unit

STEM = "policy"  # policy.safetensors + policy_config.json


@dataclass(frozen=True)
class VLAConfig:
    """A stand-in's config: the size names the network and its training budget (budgets.py); the rest
    overrides the budget where set (None: the budget's)."""

    BUDGETS: ClassVar[dict[str, Budget]] = {}

    model: str = "tiny"  # tiny | small | paper
    demos: int = 8  # demos per task (the suite profile's `demos`)
    horizon: int | None = None  # action rows a chunk predicts
    execute: int | None = None  # rows run before planning again (at most the horizon)
    flow_steps: int | None = None  # Euler steps of sampling; None: the convention's (pi0 10, GR00T 4)
    train_steps: int | None = None
    batch: int | None = None
    lr: float | None = None
    stride: int = STEPS_PER_CHUNK_STEP  # control steps each action row is held

    def __post_init__(self) -> None:
        if self.model not in self.BUDGETS:
            raise ValueError(f"{type(self).__name__}.model {self.model!r}: choose one of {sorted(self.BUDGETS)}")
        for name in ("horizon", "execute", "flow_steps", "train_steps", "batch"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
                raise ValueError(f"{type(self).__name__}.{name} {value!r}: a positive integer, "
                                 "or None for the budget's")
        if self.lr is not None and not self.lr > 0:
            raise ValueError(f"{type(self).__name__}.lr {self.lr!r}: positive, or None for the budget's")
        if self.stride < 1:
            raise ValueError(f"{type(self).__name__}.stride {self.stride}: at least 1")
        budget = self.BUDGETS[self.model]
        horizon = self.horizon or budget.net.horizon
        if (self.execute or min(budget.execute, horizon)) > horizon:
            raise ValueError(f"{type(self).__name__}.execute {self.execute} is more than the horizon {horizon}")


def episode_generator(name: str, seed: int, plan: int) -> torch.Generator:
    """A generator that depends only on (method, episode seed, plan index), never on run order or on
    what other episodes of the process drew."""
    digest = hashlib.sha256(f"{name}:{seed}:{plan}".encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(digest[:8], "little") & ((1 << 63) - 1))


class VLAMethod(Method, abstract=True):
    capabilities = frozenset({POLICY})
    needs_images = True
    needs_training = True
    version = 1
    # On a GPU run (POINTACTION_DEVICE=cuda) a fit holds a whole GPU; an episode's policy shares one four ways.
    resources = Resources(gpus=0.25, train_gpus=1.0)
    net_class: ClassVar[type]
    net_config_class: ClassVar[type]
    label: ClassVar[str]  # how it is named in tables and logs: always "(stand-in)"
    uses_corpus: ClassVar[bool] = False  # whether fit reads the suite's pretraining corpus (prepare_net)

    def __init__(self, config: VLAConfig | None = None) -> None:
        super().__init__(config)
        self.net = None

    # -- what the plan asks ----------------------------------------------------------------
    def budget(self) -> Budget:
        """The size's budget with this config's overrides."""
        cfg, b = self.config, self.config.BUDGETS[self.config.model]
        net = replace(b.net, horizon=cfg.horizon or b.net.horizon)
        train = replace(b.train, steps=cfg.train_steps or b.train.steps, batch=cfg.batch or b.train.batch,
                        lr=cfg.lr or b.train.lr)
        return replace(b, net=net, train=train, execute=min(cfg.execute or b.execute, net.horizon))

    def identity(self) -> dict:
        return {"budget": self.config.BUDGETS[self.config.model].fingerprint()}

    def cost_hints(self, image_size: tuple[int, int]) -> dict[str, float]:
        """FLOPs: 6 x parameters x tokens a training sample; 2 x parameters x tokens a sampling step, per executed
        row of a plan in evaluation (the video parts of VPP-like and Cosmos-like are not counted: an estimate)."""
        b = self.budget()
        with torch.device("meta"):  # no memory, no init: a paper-size net counts in a fraction of a second
            params = float(sum(p.numel() for p in self.net_class(b.net).parameters()))
        px, patch = getattr(b.net, "image_px", 0), getattr(b.net, "patch", 0)
        tokens = (px // patch) ** 2 + b.net.horizon if px and patch else b.net.horizon
        steps = self.config.flow_steps or 10
        rows = 60  # action rows an episode, about (horizons of 100-150 control steps, 2 a row)
        calls = steps * rows / max(1, b.execute)
        return {"params": params, "train": 6.0 * params * tokens * b.train.steps * b.train.batch,
                "train_steps": float(b.train.steps), "eval": 2.0 * params * tokens * calls, "eval_calls": calls}

    @classmethod
    def unsupported_reason(cls, task: TaskInfo) -> str | None:
        return None if task.has_expert else "no scripted expert to record training demos from"

    # -- training --------------------------------------------------------------------------
    def part_key(self, request: TrainRequest, device: torch.device) -> dict:
        """What the trained network depends on (what `execute` and `flow_steps` change is not)."""
        b = self.budget()
        spec = {"net": config_dict(b.net), "train": config_dict(b.train), "stride": self.config.stride}
        on_device = {} if device.type == "cpu" else {"device": device.type}  # other rounding: another part
        return {"spec": spec, "demos": request.demos.key, "seed": request.seed, "version": self.version, **on_device,
                **self.extra_part_key(request)}

    def extra_part_key(self, request: TrainRequest) -> dict:
        """What else a subclass's network depends on (a pretrained backbone's corpus); none here."""
        return {}

    def prepare_net(self, net, request: TrainRequest, windows) -> dict:
        """A subclass's step between making the network and training it (loading or training a backbone);
        returns timings. The stand-ins train from scratch: nothing."""
        return {}

    def fit(self, request: TrainRequest) -> dict:
        from methods.vla.train import build_net, train_net

        b, device, timings = self.budget(), resolve_device(), {}

        def build(folder: Path) -> None:
            t0 = time.perf_counter()
            request.log(f"[{self.name} {request.task}] training -> {folder.name.removesuffix('.partial')}")
            if request.pretrain is not None and not self.uses_corpus:  # a corpus of video without actions: nothing a policy head learns from
                request.log(f"[{self.name}] the pretraining corpus {request.pretrain.name} is not used: "
                            "the stand-in trains from scratch on the training set's demos")
            chunks = request.demos.chunks(b.train.span, self.config.stride)
            fallback = None if all(c.get("instruction") for c in chunks) else request.demos.instruction
            windows = windows_from_chunks(chunks, fallback, b.net.image_px)
            timings["load_demos_s"] = round(time.perf_counter() - t0, 2)
            net = build_net(self.net_class, b.net, windows, request.seed)
            timings.update(self.prepare_net(net, request, windows))
            losses = train_net(net, windows, b.train, request.seed, device, request.log)
            save_checkpoint(net, net.cfg, folder, STEM)
            timings["train_s"] = round(time.perf_counter() - t0, 2)
            (folder / "made_from.json").write_text(json.dumps(
                {"method": self.name, "label": self.label, "task": request.task, "demos": str(request.demos.path),
                 "instructions": list(windows.texts), "windows": int(windows.actions.shape[0]),
                 "seed": request.seed, "device": device_name(device), "train_s": timings["train_s"],
                 "loss_first": float(np.mean(losses[:20])), "loss_last": float(np.mean(losses[-20:]))}, indent=2))

        folder = request.parts.get_or_build(self.name, self.part_key(request, device), build)
        out = Path(request.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "components.json").write_text(json.dumps(
            {"method": self.name, "parts": {STEM: str(folder)},
             "trained_on": list(request.demos.tasks) or [request.task]}, indent=2))
        self.load(out)
        return timings

    # -- checkpoints -----------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        """The network as safetensors + its JSON config (never pickle); `load` reads it back."""
        if self.net is None:
            raise RuntimeError(f"{self.name} has nothing to save: fit or load it first")
        save_checkpoint(self.net, self.net.cfg, Path(directory), STEM)

    def load(self, directory: Path) -> None:
        """A folder `save` wrote, or a training unit's folder (its components.json names the part)."""
        folder = Path(directory)
        if not (folder / f"{STEM}.safetensors").is_file():
            folder = Path(json.loads((folder / "components.json").read_text())["parts"][STEM])
        net = self.net_class(read_config(folder, STEM, self.net_config_class))
        load_weights(net, folder, STEM)
        self.net = net.to(resolve_device()).eval()

    # -- acting ----------------------------------------------------------------------------
    def policy(self, task: TaskSpec, episode: Episode) -> Policy:
        if self.net is None:
            raise RuntimeError(f"{self.name} has no trained network: run it through a suite with `demos`, "
                               "or call load(checkpoint) first")
        return VLAPolicy(self, task, episode)


class VLAPolicy(Policy):
    """Per-episode state: the plan counter and the episode's instruction tokens; the network is read-only."""

    def __init__(self, method: VLAMethod, task: TaskSpec, episode: Episode) -> None:
        self.net, self.name, self.task, self.seed = method.net, method.name, task, episode.seed
        cfg = method.config
        self.execute = min(method.budget().execute, self.net.cfg.horizon)
        self.steps = cfg.flow_steps or self.net.flow.default_steps
        self.dt = task.control_dt * cfg.stride
        self.plans, self.infer_s = 0, 0.0
        self._text: tuple[str, torch.Tensor, torch.Tensor] | None = None

    def reset(self, obs: Observation) -> None:
        if obs.rgb is None:
            raise ValueError(f"{self.name} needs rendered observations (rgb)")

    def act(self, obs: Observation) -> ActionChunk:
        chunk = self.plan(obs)
        return ActionChunk(chunk.actions[: self.execute], chunk.control, chunk.dt)

    @torch.no_grad()
    def plan(self, obs: Observation) -> ActionChunk:
        """The whole predicted chunk (horizon rows) from `obs`; `act` runs its first `execute` rows."""
        t0 = time.perf_counter()
        net = self.net
        device = net.action_norm.mean.device
        instruction = obs.instruction or self.task.instruction
        if self._text is None or self._text[0] != instruction:
            self._text = (instruction, *net.text.raw([instruction]))
        _, text, mask = self._text
        image = to_unit(resize_images(obs.rgb, net.cfg.image_px))[None].to(device)
        state = net.state_norm.norm(torch.as_tensor(pad_state(obs.proprio, net.cfg.state_dim))[None].to(device))
        noise = torch.randn((1, net.cfg.horizon, net.cfg.action_dim), generator=episode_generator(
            self.name, self.seed, self.plans)).to(device)
        x = net.sample(image, text.to(device), mask.to(device), state, noise, self.steps)
        actions = net.action_norm.clip(net.action_norm.denorm(x))[0].cpu().numpy()
        self.plans += 1
        self.infer_s += time.perf_counter() - t0
        return ActionChunk(rot6d_to_ee(actions), EE_CONTROL, self.dt)

    def episode_info(self) -> dict:
        return {"plans": self.plans, "infer_s": round(self.infer_s, 3), "flow_steps": self.steps}
