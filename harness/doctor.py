"""`harness doctor`: what works on this machine, each failure with its exact fix.

Each check runs in its own subprocess with a time limit, so a native crash or a hang in one
simulator (a missing GL driver can segfault) is reported instead of taking the doctor down.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Callable

SETUP = "sudo bash scripts/setup_system.sh"


@dataclass(frozen=True)
class Check:
    name: str
    fix: str
    run: Callable[[], str]  # returns a detail line; raises on failure


def _torch() -> str:
    import os

    import torch

    return (f"torch {torch.__version__}, {torch.get_num_threads()} threads on {os.cpu_count()} CPUs, "
            f"CUDA {'available' if torch.cuda.is_available() else 'not available'}")


def _device() -> str:
    from methods.common.device import device_name, resolve_device

    return f"PointAction's parts on {device_name(resolve_device())}"  # raises, saying why, on a bad name


def _mujoco_render() -> str:
    from tasks.sim_env import configure_rendering

    configure_rendering()
    import os

    import mujoco

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><light pos='0 0 1'/><geom type='sphere' size='.1'/></worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, 32, 32) as r:
        r.update_scene(data)
        img = r.render()
    return f"mujoco {mujoco.__version__}, MUJOCO_GL={os.environ['MUJOCO_GL']}, rendered {img.shape}"


def _timed_task(cls_path: str, render: bool) -> str:
    from harness.core.registry import import_target
    from tasks.base import TaskOptions

    cls = import_target(cls_path, "task")
    t = time.perf_counter()
    task = cls(TaskOptions(render=render, image_size=(64, 64)))
    build = time.perf_counter() - t
    task.reset(0)

    t = time.perf_counter()
    for _ in range(10):
        task.step((task.spec.action_low + task.spec.action_high) / 2)
    rate = 10 / (time.perf_counter() - t)
    task.close()
    return f"{cls.name}: built in {build:.1f} s, {rate:.0f} steps/s{' with a 64x64 RGB-D camera' if render else ''}"


def _vulkan() -> str:
    out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "mesa-vulkan-drivers"],
                         capture_output=True, text=True)
    ver = out.stdout.strip()
    if not ver:
        raise RuntimeError("mesa-vulkan-drivers is not installed")
    major = int(ver.split(".")[0].split(":")[-1])
    if major < 25:
        raise RuntimeError(f"mesa-vulkan-drivers {ver} is too old for SAPIEN (needs >= 25)")
    return f"mesa-vulkan-drivers {ver}"


def _robocasa() -> str:
    from tasks.robocasa.adapter import robocasa_missing

    missing = robocasa_missing()
    if missing:
        raise RuntimeError(missing)
    return "robocasa and its kitchen assets found"


CHECKS = [
    Check("torch", "pip install torch==2.13.0 (see README, Set-up)", _torch),
    Check("device", "unset POINTACTION_DEVICE (the CPU), or give cpu, cuda, cuda:N or auto (README, PointAction)",
          _device),
    Check("mujoco-render", f"apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6, or {SETUP}; "
          "or try MUJOCO_GL=osmesa", _mujoco_render),
    Check("robosuite", "pip install robosuite==1.5.2 mujoco==3.3.7", lambda: _timed_task(
        "tasks.robosuite.tasks:Lift", False)),
    Check("robosuite-render", f"apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri; or {SETUP}",
          lambda: _timed_task("tasks.robosuite.tasks:Lift", True)),
    Check("vulkan", "add bookworm-backports and apt-get install -t bookworm-backports mesa-vulkan-drivers "
          f"libvulkan1 ({SETUP} does both)", _vulkan),
    Check("maniskill", f"pip install mani-skill==3.0.1; SAPIEN needs Mesa >= 25 Vulkan: {SETUP}",
          lambda: _timed_task("tasks.maniskill.tasks:PickCube", False)),
    Check("maniskill-render", f"SAPIEN renders on lavapipe from Mesa >= 25: {SETUP}",
          lambda: _timed_task("tasks.maniskill.tasks:PickCube", True)),
    Check("robocasa (optional)", "suites go on without RoboCasa365 tasks with --skip-unavailable", _robocasa),
]


def run_one(name: str) -> dict:
    check = next(c for c in CHECKS if c.name == name)
    try:
        return {"ok": True, "detail": check.run()}
    except Exception as e:  # reported, with the fix, by the parent
        return {"ok": False, "detail": f"{type(e).__name__}: {str(e).strip()[:300]}"}


def doctor(timeout: float = 180.0) -> int:
    failures = 0
    for check in CHECKS:
        t = time.perf_counter()
        try:
            proc = subprocess.run([sys.executable, "-m", "harness.doctor", check.name], capture_output=True,
                                  text=True, timeout=timeout)
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
            result = json.loads(lines[-1]) if lines else {
                "ok": False, "detail": f"crashed (exit {proc.returncode}): {proc.stderr.strip()[-300:]}"}
        except subprocess.TimeoutExpired:
            result = {"ok": False, "detail": f"no answer in {timeout:.0f} s (a download prompt or a hung driver)"}
        mark = "ok  " if result["ok"] else "FAIL"
        print(f"[{mark}] {check.name:20s} {result['detail']}  ({time.perf_counter() - t:.1f} s)")
        if not result["ok"]:
            print(f"       fix: {check.fix}")
            failures += not check.name.endswith("(optional)")
    print("all required checks passed" if not failures else f"{failures} required check(s) failed")
    return 1 if failures else 0


if __name__ == "__main__":
    print(json.dumps(run_one(sys.argv[1])))
