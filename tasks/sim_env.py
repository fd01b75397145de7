"""Process-level environment set-up shared by the simulator adapters: rendering back-ends, the
garbage collector around scene rebuilds, and the messages that name the missing system package when
a simulator cannot start."""

from __future__ import annotations

import gc
import os
import tempfile

from harness.core.errors import SimulatorUnavailable

SETUP_HINT = "run `sudo bash scripts/setup_system.sh` (or see README, Set-up)"


def configure_rendering() -> None:
    """Set before mujoco / sapien are imported; a user's own setting wins."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    if not os.environ.get("XDG_RUNTIME_DIR"):
        # svulkan2 warns on every start without one; any private writable folder will do.
        path = os.path.join(tempfile.gettempdir(), f"harness-xdg-{os.getuid()}")
        os.makedirs(path, mode=0o700, exist_ok=True)
        os.environ["XDG_RUNTIME_DIR"] = path


_FROZEN = False


def freeze_loaded_objects() -> None:
    """Once per process, before its first ManiSkill env: collect, then leave every object the process
    holds by then (the interpreter's, torch's, SAPIEN's modules) out of later full collections.
    Why: ManiSkill's scene rebuild (every reset here, reconfiguration_freq=1) runs a full
    `gc.collect()`, which walks all ~330k objects a worker holds to free the ~220 that the old scene
    left in reference cycles: 0.25 s of a 0.34 s PickCube reset. After the freeze it walks only what
    came since: 0.10 s a reset, the same objects freed, memory flat over 200 resets. What is frozen
    and dies later in a cycle is never freed: no ManiSkill scene (none exists yet), at most what the
    process held then, once (say a robosuite env built earlier and closed later)."""
    global _FROZEN
    if not _FROZEN:
        gc.collect()  # what is garbage now is freed, not frozen
        gc.freeze()
        _FROZEN = True


def sapien_failure(err: BaseException) -> SimulatorUnavailable:
    text = str(err).strip()
    low = text.lower()
    if "eoferror" in low or "download" in low or isinstance(err, EOFError):
        return SimulatorUnavailable(
            "ManiSkill3 asked to download assets, which cannot be fetched here (" + text[:200] + ")")
    if isinstance(err, ImportError):
        return SimulatorUnavailable(f"ManiSkill3 is not importable ({text[:200]}): pip install mani-skill==3.0.1")
    # SAPIEN needs a Vulkan device even without cameras (materials need one); its errors read
    # "Failed to find a supported physical device" or "vk::createInstanceUnique: ErrorIncompatibleDriver".
    return SimulatorUnavailable(
        f"ManiSkill3/SAPIEN failed to start ({text[:200]}). SAPIEN renders on the CPU with Vulkan "
        "on llvmpipe from Mesa >= 25 (Debian package mesa-vulkan-drivers from bookworm-backports, "
        "plus libvulkan1): add bookworm-backports, then "
        "`apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1`; " + SETUP_HINT)


def mujoco_failure(err: BaseException) -> SimulatorUnavailable:
    text = str(err)
    gl = os.environ.get("MUJOCO_GL", "egl")
    pkg = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6"}.get(gl, "libegl1")
    low = text.lower()
    if "egl" in low or "osmesa" in low or "gl" in low or "display" in low:
        return SimulatorUnavailable(
            f"MuJoCo could not render with MUJOCO_GL={gl} ({text.strip()[:200]}). "
            f"Install `apt-get install {pkg}`, or set MUJOCO_GL=osmesa with libosmesa6; " + SETUP_HINT)
    if "get_joint_qpos_addr" in low or isinstance(err, AssertionError):
        return SimulatorUnavailable(
            "robosuite 1.5.2 failed on reset, which happens with mujoco other than 3.3.x: "
            "`pip install mujoco==3.3.7`")
    return SimulatorUnavailable(f"robosuite/MuJoCo failed to start: {text[:300]}")
