"""PointAction's action decoder at the paper's size against its FLOP floor: goal within 2x.

The decoder is the `paper` budget's (methods/pointaction/budgets.py: 512 robot points a frame, width 256,
6 AdaLN blocks, 4 heads, the DP3 point MLP 64-128-256), for one plan: 49 frames x 512 points, 10 DDIM
steps, batch 1, float32, random weights and points (the cost does not depend on the values). What is
timed is `decoder.sample_actions`, what a plan runs (best of k, after a warm-up call).

The floor is the work the plan cannot avoid -- the point encoder once (its input does not change between
steps) and the denoiser 10 times -- in FLOPs: 2 x the multiply-adds of every Linear and attention product,
counted analytically and by torch.utils.flop_counter.FlopCounterMode over `model.encode` and `model.denoise`
(the larger of the two: the counter misses the attention inside MultiheadAttention's fused inference path),
divided by this machine's float32 matmul rate, measured in the same process and thread count on the
decoder's largest product (the point MLP's 128 -> 256 layer over 49 x 512 points: a (25088 x 128) @
(128 x 256) torch.matmul), interleaved with the decoder's timings so both see the same machine.
measured = sample_actions seconds / floor seconds.

detail also has the FLOPs of calling the whole model (encoder included) at every step, what
sample_actions did before issue 35 (18.5-19x the floor at load ~6.5; now it encodes once, 7.4-8.7x), and
the time of a DDIM loop with the encoder run once (`encode_once_s`; its actions are checked equal to
sample_actions').

    .venv/bin/python benchmarks/bench_decoder.py [--quick]     # --quick: fewer repeats
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import main, result  # noqa: E402

FRAMES, POINTS, STEPS = 49, 512, 10
GOAL_X = 2.0


def paper_decoder():
    import torch

    from methods.pointaction.budgets import BUDGETS
    from methods.pointaction.decoder import PointActionDecoder

    cfg = dataclasses.replace(BUDGETS["paper"].decoder, chunk=FRAMES, action_dim=7, state_dim=16,
                              inputs=("robot",), infer_steps=STEPS)
    assert cfg.n_points == POINTS, cfg
    torch.manual_seed(0)
    return PointActionDecoder(cfg).eval()


def counted_flops(fn) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def analytic_flops(cfg, batch: int = 1) -> dict[str, int]:
    """2 x multiply-adds of every Linear and attention product: the point encoder once, the denoiser once."""
    rows = batch * FRAMES * cfg.n_points
    enc, last = 0, 3
    for w in cfg.point_widths:
        enc += 2 * rows * last * w
        last = w
    enc += 2 * batch * FRAMES * last * cfg.point_feature  # the projection, per frame after the max-pool
    h, t = cfg.hidden, FRAMES
    den = 2 * batch * t * (cfg.action_dim + cfg.point_feature) * h  # input projection
    den += 2 * batch * (h * h * 2 + cfg.state_dim * h + h * h)  # t_mlp (2 layers) + s_mlp (2 layers)
    per_block = (2 * batch * t * h * 3 * h  # q, k, v
                 + 2 * 2 * batch * t * t * h  # scores and the weighted sum, over all heads
                 + 2 * batch * t * h * h  # out projection
                 + 2 * 2 * batch * t * h * 4 * h  # MLP, 4x wide
                 + 2 * batch * h * 6 * h)  # AdaLN modulation
    den += cfg.depth * per_block + 2 * batch * h * 2 * h + 2 * batch * t * h * cfg.action_dim  # final layer
    return {"encoder": enc, "denoiser": den}


def run(quick: bool = False) -> list[dict]:
    import torch

    from methods.pointaction.decoder import sample_actions, schedulers

    k = 2 if quick else 3
    model = paper_decoder()
    cfg = model.cfg
    g = torch.Generator().manual_seed(0)
    points = torch.randn((1, FRAMES, POINTS, 3), generator=g) * 0.2
    state = torch.randn((1, cfg.state_dim), generator=g)
    _, ddim = schedulers(cfg)
    torch.set_grad_enabled(False)

    def plan():
        return sample_actions(model, ddim, {"robot": points}, state, torch.Generator().manual_seed(1))

    def plan_encode_once():  # sample_actions with the encoder hoisted out of the DDIM loop
        ddim.set_timesteps(cfg.infer_steps)
        p = model.norm_inputs({"robot": points})
        s = model.norm_state(state)
        x = torch.randn((1, FRAMES, cfg.action_dim), generator=torch.Generator().manual_seed(1))
        feats = model.encode(p)
        for t in ddim.timesteps:
            x = ddim.step(model.denoise(x, t.expand(1), feats, s), t, x).prev_sample
        return x * model.action_std + model.action_mean

    # FLOPs: the counter over one encode, one denoise, and a whole plan.
    p = model.norm_inputs({"robot": points})
    s = model.norm_state(state)
    x0 = torch.zeros((1, FRAMES, cfg.action_dim))
    t0 = torch.tensor([50])
    feats = model.encode(p)
    enc_flops = counted_flops(lambda: model.encode(p))
    den_flops = counted_flops(lambda: model.denoise(x0, t0, feats, s))
    plan_flops = counted_flops(plan)
    analytic = analytic_flops(cfg)
    # The counter does not see inside nn.MultiheadAttention's fused inference path
    # (torch._native_multi_head_attention), so its denoiser count lacks the attention products: each part
    # counts at the larger of the two (the analytic count of the encoder equals the counter's).
    enc, den = max(enc_flops, analytic["encoder"]), max(den_flops, analytic["denoiser"])
    floor_flops = enc + STEPS * den
    run_flops = STEPS * (enc + den)  # what sample_actions runs: the whole model at every step

    # The matmul rate on the decoder's largest product, and the plan, interleaved.
    a = torch.randn(FRAMES * POINTS, 128)
    b = torch.randn(128, 256)
    mm_flops = 2 * a.shape[0] * a.shape[1] * b.shape[1]
    reps = max(1, int(0.25 * 50e9 / mm_flops))  # about 0.25 s a round at 50 GFLOP/s

    def matmul_round() -> float:
        start = time.perf_counter()
        for _ in range(reps):
            torch.matmul(a, b)
        return (time.perf_counter() - start) / reps

    same = torch.equal(plan(), plan_encode_once())  # also the warm-up of both
    matmul_round()
    mm_s, plan_s, once_s = [], [], []
    for _ in range(k):
        mm_s.append(matmul_round())
        start = time.perf_counter()
        plan()
        plan_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        plan_encode_once()
        once_s.append(time.perf_counter() - start)
        mm_s.append(matmul_round())
    rate = mm_flops / min(mm_s)
    floor_s = floor_flops / rate
    measured_s, encode_once_s = min(plan_s), min(once_s)
    ratio = measured_s / floor_s
    return [result("decoder_paper_49x512_ddim10_vs_floor", ratio, "x", f"<= {GOAL_X:g}x the FLOP floor",
                   ratio <= GOAL_X,
                   measured_s=round(measured_s, 4), floor_s=round(floor_s, 4), floor_flops=floor_flops,
                   encoder_flops=enc, denoiser_flops_per_step=den,
                   counter_encoder_flops=enc_flops, counter_denoiser_flops=den_flops, counter_plan_flops=plan_flops,
                   sample_actions_flops=run_flops, sample_actions_flops_over_floor=round(run_flops / floor_flops, 2),
                   matmul_shape=[list(a.shape), list(b.shape)], matmul_gflops=round(rate / 1e9, 2),
                   achieved_gflops=round(run_flops / measured_s / 1e9, 2),
                   encode_once_s=round(encode_once_s, 4), encode_once_over_floor=round(encode_once_s / floor_s, 2),
                   encode_once_same_actions=same, threads=torch.get_num_threads(),
                   plan_times_s=[round(x, 4) for x in plan_s], load_average_1min=round(os.getloadavg()[0], 2))]


if __name__ == "__main__":
    main(run, __doc__)
