"""Fitting a stand-in's network on training windows: normalisation from the training set, AdamW with a
linear warm-up and cosine decay, gradient clipping, an optional moving average of the weights. Every
random draw (init, batches, noise, flow times, augmentation) derives from the seed."""

from __future__ import annotations

import copy
import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np
import torch
from torch import nn

from harness.core.progress import Meter
from methods.vla.budgets import TrainBudget
from methods.vla.data import Windows, draw


def prepare(net: nn.Module, raw: dict, texts: torch.Tensor, text_mask: torch.Tensor,
            device: torch.device | None = None) -> dict:
    """A drawn batch (data.draw) -> the network's inputs on `device`: state and actions normalised, each
    example's instruction as its word vectors and mask."""
    device = device or net.action_norm.mean.device
    idx = raw["instruction"]
    out = {"image": raw["image"].to(device), "text": texts[idx].to(device), "text_mask": text_mask[idx].to(device),
           "state": net.state_norm.norm(raw["state"].to(device)),
           "actions": net.action_norm.norm(raw["actions"].to(device))}
    if "future_image" in raw:
        out["future_image"] = raw["future_image"].to(device)
        out["future_state"] = net.state_norm.norm(raw["future_state"].to(device))
        out["value_steps"] = raw["value_steps"].to(device)
    return out


def build_net(net_class: type, cfg, windows: Windows, seed: int) -> nn.Module:
    """The network for this training set (its proprio width), seeded before its weights are made, its
    normalisation fitted on every window."""
    torch.manual_seed(seed)
    net = net_class(replace(cfg, state_dim=windows.state_dim))
    net.action_norm.fit(windows.actions)
    net.state_norm.fit(windows.state)
    return net


def train_net(net: nn.Module, windows: Windows, budget: TrainBudget, seed: int,
              device: torch.device = torch.device("cpu"), log: Callable[[str], None] | None = None) -> list[float]:
    """Train `net` in place for `budget.steps` steps; returns the loss per step. The saved weights are the
    moving average where `budget.ema` > 0."""
    texts, masks = net.text.raw(list(windows.texts))
    net.to(device).train()
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=budget.lr, betas=budget.betas, weight_decay=budget.weight_decay)
    warm = max(1, min(budget.warmup, budget.steps // 2))

    def lr_at(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        return 0.5 * (1 + math.cos(math.pi * (step - warm) / max(1, budget.steps - warm)))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, lr_at)
    ema = copy.deepcopy(net).requires_grad_(False) if budget.ema > 0 else None
    gen = torch.Generator().manual_seed(seed)
    losses, t0 = [], time.perf_counter()
    meter = Meter(budget.steps, f"train {type(net).__name__}", unit="steps")
    for step in range(budget.steps):
        raw = draw(windows, net.cfg.horizon, budget.batch, gen, budget.shift_px, getattr(net, "needs_future", False))
        batch = prepare(net, raw, texts, masks, device)
        loss = net.loss(batch, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), budget.clip)
        opt.step()
        sched.step()
        if ema is not None:
            with torch.no_grad():
                for e, p in zip(ema.parameters(), net.parameters()):
                    e.lerp_(p, 1.0 - budget.ema)
        losses.append(loss.item())
        meter.advance(note=f"loss {losses[-1]:.3f}")
    meter.close()
    if ema is not None:
        net.load_state_dict(ema.state_dict())
    if log is not None and losses:
        k = max(1, min(20, len(losses) // 4))
        log(f"  {type(net).__name__}: {sum(p.numel() for p in net.parameters()) / 1e6:.2f} M params, {budget.steps} "
            f"steps, loss {np.mean(losses[:k]):.3f} -> {np.mean(losses[-k:]):.3f}, {time.perf_counter() - t0:.0f} s")
    return losses
