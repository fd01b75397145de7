"""robosuite 1.5 tasks on MuJoCo, rendered on the CPU through EGL (or OSMesa)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from harness.core.api import CameraSpec, Observation, TaskSpec
from harness.core.geometry import depth_to_xyz
from tasks.base import StepResult, Task
from tasks.regimes import Appearance, ood_appearance
from tasks.sim_env import configure_rendering, mujoco_failure

# Geoms whose names start with these belong to the robot (arm, gripper, mount): robosuite's own
# 'robot_only' segmentation is silently treated as 'element', so the mask is built from names.
ROBOT_GEOM_PREFIXES = ("robot0_", "gripper0_", "mount0_", "fixed_mount0_")
# Proprio: joint positions (7 on Panda, 6 on UR5e, ...), end-effector position and quaternion, fingers.
PROPRIO_KEYS = ("robot0_joint_pos", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


# robosuite's arena materials by role, for ood-env recolouring (mat_rgba tints their textures).
ARENA_MATERIALS = {"table": ("table_ceramic", "table_mat", "table_legs_metal"), "floor": ("floorplane",),
                   "walls": ("walls_mat",)}


class RobosuiteTask(Task):
    simulator = "robosuite"
    regimes = ("id", "ood-env")
    version = 2  # 2: the scene is built from a fixed seed (object sizes no longer vary per build)
    env_name: ClassVar[str]
    robosuite_robot: ClassVar[str] = "Panda"
    camera: ClassVar[str] = "frontview"
    # robosuite's own views show either the table (agentview) or a distant robot (frontview); the
    # camera is moved to a three-quarter view that sees arm and objects, as ManiSkill's base camera
    # does: (eye, target, vertical field of view in degrees), world frame.
    camera_pose: ClassVar[tuple | None] = ((0.6, 0.45, 1.5), (-0.25, 0.0, 0.9), 60.0)
    control = "osc_pose_delta"
    control_freq: ClassVar[int] = 20
    env_kwargs: ClassVar[dict] = {}  # extra robosuite.make arguments of this task

    def _build(self) -> None:
        configure_rendering()
        try:
            import robosuite
            from robosuite.utils import camera_utils
        except Exception as e:  # mujoco raises at import when its GL back-end is missing
            raise mujoco_failure(e) from e
        self._camera_utils = camera_utils
        render = self.options.render
        h, w = self.options.image_size
        try:
            self.env = robosuite.make(
                self.env_name, robots=self.robosuite_robot, has_renderer=False,
                has_offscreen_renderer=render, use_camera_obs=render,
                camera_names=self.camera, camera_heights=h, camera_widths=w,
                camera_depths=render, camera_segmentations="element" if render else None,
                # hard_reset=False: reset in 0.03 s instead of 1.2 s, and the render context survives.
                hard_reset=False, control_freq=self.control_freq, horizon=10 * self.horizon,
                ignore_done=True, reward_shaping=False,
                # The model is built once from env.rng (Lift's cube size, say): seed it, so every
                # worker's copy of a task is the same scene. reset(seed) re-seeds placement.
                seed=0, **self.env_kwargs)
            if render:
                self._place_camera()
                self._fast_render_context()
            self._cameras_on = True
            self.env.reset()
        except Exception as e:
            raise mujoco_failure(e) from e
        low, high = self.env.action_spec
        self._spec = TaskSpec(
            name=self.name, simulator=self.simulator, robot=self.robot, instruction=self.instruction,
            horizon=self.horizon, control=self.control, action_dim=int(low.shape[0]),
            action_low=np.asarray(low, np.float32), action_high=np.asarray(high, np.float32),
            control_dt=1.0 / self.control_freq, proprio_dim=self._proprio_dim(), image_size=(h, w))
        model = self.env.sim.model
        self._light_diffuse = np.array(model._model.light_diffuse)
        self._robot_geoms = np.array(
            [i for i in range(model.ngeom)
             if (model.geom_id2name(i) or "").startswith(ROBOT_GEOM_PREFIXES)], dtype=np.int64)

    def _proprio_dim(self) -> int:
        obs = self.env._get_observations(force_update=True)
        return int(sum(np.asarray(obs[k]).size for k in PROPRIO_KEYS))

    def _place_camera(self) -> None:
        if self.camera_pose is None:
            return
        eye, target, fovy = self.camera_pose
        model = self.env.sim.model._model
        cid = self.env.sim.model.camera_name2id(self.camera)
        model.cam_pos[cid] = eye
        model.cam_quat[cid] = look_at_quat(np.asarray(eye, float), np.asarray(target, float))
        model.cam_fovy[cid] = fovy

    def _fast_render_context(self) -> None:
        """Reflections and MSAA off: about 3x faster CPU rendering with no effect on depth/masks."""
        import mujoco
        from robosuite.utils.binding_utils import MjRenderContextOffscreen

        sim = self.env.sim
        sim.model._model.vis.quality.offsamples = 0
        sim._render_context_offscreen = None
        ctx = MjRenderContextOffscreen(sim, device_id=-1)
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0

    @property
    def spec(self) -> TaskSpec:
        return self._spec

    def _apply_appearance(self, look: Appearance) -> None:
        import mujoco

        model = self.env.sim.model._model
        for part, names in ARENA_MATERIALS.items():
            for name in names:
                mid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, name)
                if mid >= 0:
                    model.mat_rgba[mid, :3] = look.rgb(part)
        model.light_diffuse[:] = np.clip(self._light_diffuse * look.light_scale, 0, 1)

    def reset(self, seed: int) -> Observation:
        # robosuite draws robot noise and object placement from env.rng; the placement sampler keeps
        # its own reference, so both are replaced to make the seed alone decide the initial state.
        rng = np.random.default_rng(int(seed))
        self.env.rng = rng
        sampler = getattr(self.env, "placement_initializer", None)
        if sampler is not None:
            _set_rng(sampler, rng)
        if self.options.regime == "ood-env":
            self._apply_appearance(ood_appearance(seed))  # before reset, so its render shows it
        self._cameras(True)
        obs = self.env.reset()
        return self._observation(obs)

    def step(self, action: np.ndarray, observe: bool = True) -> StepResult:
        # robosuite renders enabled cameras inside step; they are kept off there and, where the step is
        # observed, sampled once at its end, which is what a step with them on returns
        # (tests/test_observations.py). Only the cameras are sampled: forcing every observable would
        # shift the proprio sensors' sampling clock and the next steps would read stale poses.
        self._cameras(False)
        obs, _, _, _ = self.env.step(self.check_action(action))
        if observe and self.options.render:
            self._cameras(True)
            for observable in self._camera_observables():  # image first: it caches the depth it renders
                observable.update(timestep=0.0, obs_cache=self.env._obs_cache, force=True)
            obs = self.env._get_observations()
        return StepResult(self._observation(obs, observe), bool(self.success()))

    def _camera_observables(self) -> list:
        return [o for name, o in self.env._observables.items() if name.startswith(f"{self.camera}_")]

    def _cameras(self, on: bool) -> None:
        """Switch the camera observables on or off (no-op without rendering)."""
        if not self.options.render or on == self._cameras_on:
            return
        for observable in self._camera_observables():
            observable.set_enabled(on)
        self._cameras_on = on

    def success(self) -> bool:
        """The simulator's own success test; a task with another goal in the same scene overrides it."""
        return self.env._check_success()

    def privileged_extra(self) -> dict:
        """Task-specific privileged values beyond the observation's object poses (e.g. a target)."""
        return {}

    def close(self) -> None:
        self.env.close()

    # -- observation -----------------------------------------------------------------------
    def privileged(self, obs: dict) -> dict:
        keys = [k for k in obs if k.endswith(("_pos", "_quat")) and not k.startswith("robot0_joint")]
        out = {k: np.asarray(obs[k], np.float32).copy() for k in keys}
        out.update({k: np.asarray(v, np.float32) for k, v in self.privileged_extra().items()})
        return out

    def camera_spec(self) -> CameraSpec:
        h, w = self.options.image_size
        cu = self._camera_utils
        return CameraSpec(intrinsics=np.asarray(cu.get_camera_intrinsic_matrix(self.env.sim, self.camera, h, w)),
                          cam2world=np.asarray(cu.get_camera_extrinsic_matrix(self.env.sim, self.camera)))

    def _observation(self, obs: dict, images: bool = True) -> Observation:
        proprio = np.concatenate([np.asarray(obs[k]).reshape(-1) for k in PROPRIO_KEYS]).astype(np.float32)
        fields: dict = {}
        if self.options.render and images:
            c = self.camera
            # robosuite returns images in the OpenGL convention (bottom row first): flip back.
            rgb = np.ascontiguousarray(obs[f"{c}_image"][::-1])
            depth = self._camera_utils.get_real_depth_map(self.env.sim, obs[f"{c}_depth"][::-1, :, 0])
            depth = np.ascontiguousarray(depth, dtype=np.float32)
            seg = obs[f"{c}_segmentation_element"][::-1, :, 0]
            camera = self.camera_spec()
            fields = dict(rgb=rgb.astype(np.uint8), depth=depth, xyz=depth_to_xyz(depth, camera),
                          robot_mask=np.isin(seg, self._robot_geoms), camera=camera)
        return Observation(proprio=proprio, instruction=self.instruction,
                           privileged=self.privileged(obs), **fields)


def look_at_quat(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo camera orientation (w, x, y, z) looking from eye at target, world z up.
    A MuJoCo camera looks along its -z axis with +y up."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    z = -forward
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z], axis=1)
    from scipy.spatial.transform import Rotation

    qx, qy, qz, qw = Rotation.from_matrix(rot).as_quat()
    return np.array([qw, qx, qy, qz])


def _set_rng(sampler, rng) -> None:
    sampler.rng = rng
    for child in getattr(sampler, "samplers", {}).values():  # SequentialCompositeSampler
        _set_rng(child, rng)
