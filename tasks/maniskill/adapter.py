"""ManiSkill3 tasks on the CPU simulator and the CPU (lavapipe) renderer."""

from __future__ import annotations

from contextlib import contextmanager
from typing import ClassVar

import numpy as np

from harness.core.api import CameraSpec, Observation, TaskSpec
from harness.core.geometry import depth_to_xyz
from tasks.base import StepResult, Task
from tasks.regimes import Appearance, ood_appearance
from tasks.sim_env import configure_rendering, freeze_loaded_objects, sapien_failure

CAMERA = "base_camera"


def _np(x) -> np.ndarray:
    """ManiSkill returns batched torch tensors even on the CPU backend; take the single env."""
    if hasattr(x, "cpu"):
        x = x.cpu().numpy()
    x = np.asarray(x)
    return x[0] if x.ndim and x.shape[0] == 1 else x


class ManiSkillTask(Task):
    simulator = "maniskill"
    regimes = ("id", "ood-env")
    env_id: ClassVar[str]
    robot_uid: ClassVar[str] = "panda"
    control = "pd_joint_pos"
    # ManiSkill's motion-planning solution to use (its env id); defaults to env_id.
    solution: ClassVar[str | None] = None
    # 2: every reset rebuilds the scene, so an episode depends on its seed alone (reconfiguration_freq);
    # 3: ee_pose actions are solved from the current scene's robot (tasks.control.ManiSkillEE)
    version: ClassVar[int] = 3

    def _build(self) -> None:
        configure_rendering()
        try:
            import gymnasium as gym
            import mani_skill.envs  # noqa: F401  (registers the environments)

            import tasks.maniskill.custom_envs  # noqa: F401  (registers the unseen-task variants)
        except ImportError as e:
            raise sapien_failure(e) from e
        h, w = self.options.image_size
        obs_mode = "rgb+depth+segmentation" if self.options.render else "state_dict"
        kwargs = dict(obs_mode=obs_mode, control_mode=self.control, sim_backend="cpu",
                      render_backend="cpu", robot_uids=self.robot_uid,
                      # The runner enforces the horizon; experts may run past the env's default.
                      max_episode_steps=10 * self.horizon,
                      # Every reset rebuilds the scene: PhysX keeps state across resets of one scene, so
                      # a seed's episode depended on the episodes run before it in the same process
                      # (PushCube 100002 after 100007: joints 6 mm off from step 44). ~0.1 s a reset
                      # (freeze_loaded_objects keeps its garbage collection short).
                      reconfiguration_freq=1)
        if self.options.render:
            kwargs["sensor_configs"] = dict(width=w, height=h)
        self._obs_mode = obs_mode
        freeze_loaded_objects()  # each reset's rebuild collects garbage; this keeps that cheap
        try:
            self.env = gym.make(self.env_id, **kwargs)
        except Exception as e:  # SAPIEN raises RuntimeError for a missing Vulkan device
            raise sapien_failure(e) from e
        u = self.env.unwrapped
        self._scene_built()
        space = self.env.action_space
        self._spec = TaskSpec(
            name=self.name, simulator=self.simulator, robot=self.robot, instruction=self.instruction,
            horizon=self.horizon, control=self.control, action_dim=int(space.shape[-1]),
            action_low=np.asarray(space.low, np.float32).reshape(-1),
            action_high=np.asarray(space.high, np.float32).reshape(-1),
            control_dt=float(1.0 / u.control_freq), proprio_dim=16, image_size=(h, w))

    def _scene_built(self) -> None:
        """What each (re)built scene needs before its first observation."""
        u = self.env.unwrapped
        # ManiSkill hides some markers from its sensor cameras (PickCube's goal_site), as its state
        # observations carry their positions. Ours carry none and the instruction names the green
        # goal, so a policy that plans from images must see it: the cameras show every object.
        for obj in u._hidden_objects:
            obj.show_visual()  # the build rendered once already, hiding them
        u._hidden_objects.clear()
        robot_links = {link.name for link in u.agent.robot.links}
        self._robot_ids = np.array(sorted(
            i for i, obj in u.segmentation_id_map.items()
            if type(obj).__name__ == "Link" and obj.name in robot_links), dtype=np.int64)

    @property
    def spec(self) -> TaskSpec:
        return self._spec

    def reset(self, seed: int) -> Observation:
        # Rebuilds the scene (reconfiguration_freq=1). Its first frame is rendered only once the new
        # scene shows its markers and wears the regime's look.
        with self._state_only(self.options.render):
            obs, _ = self.env.reset(seed=int(seed))
        self._scene_built()
        if self.options.regime == "ood-env":
            self._apply_appearance(ood_appearance(seed))
        if self.options.render:
            obs = self.env.unwrapped.get_obs()
        return self._observation(obs)

    @contextmanager
    def _state_only(self, on: bool = True):
        """ManiSkill renders in get_obs at the end of reset and step, by obs_mode: in here, with `on`,
        they render nothing and leave the simulation as it is."""
        u = self.env.unwrapped
        if on:
            u._obs_mode = "state_dict"
        try:
            yield
        finally:
            u._obs_mode = self._obs_mode

    def _apply_appearance(self, look: Appearance) -> None:
        import sapien

        u = self.env.unwrapped
        for actor_name, part in (("table-workspace", "table"), ("ground", "floor")):
            actor = u.scene.actors.get(actor_name)
            if actor is None:
                continue
            for obj in actor._objs:
                body = obj.find_component_by_type(sapien.render.RenderBodyComponent)
                for shape in body.render_shapes:
                    for piece in getattr(shape, "parts", [shape]):
                        piece.material.base_color_texture = None  # the texture is training's look
                        piece.material.base_color = [*look.rgb(part).tolist(), 1.0]
        # The scene was just built with its own lighting (every reset rebuilds it): scale that once.
        for sub in u.scene.sub_scenes:
            for light in (c for e in sub.entities for c in e.components if "Light" in type(c).__name__):
                light.color = (np.array(light.color) * look.light_scale).tolist()
            sub.ambient_light = (np.array(sub.ambient_light) * look.light_scale).tolist()

    def step(self, action: np.ndarray, observe: bool = True) -> StepResult:
        images = self.options.render and observe
        with self._state_only(self.options.render and not observe):  # the next observing step renders
            obs, _, _, _, info = self.env.step(self.check_action(action))
        return StepResult(self._observation(obs, images), bool(_np(info["success"])))

    def close(self) -> None:
        self.env.close()

    # -- observation -----------------------------------------------------------------------
    def privileged(self) -> dict:
        """Simulator state for experts and oracles (world frame)."""
        u = self.env.unwrapped
        out = {"tcp_pose": np.concatenate([_np(u.agent.tcp.pose.p), _np(u.agent.tcp.pose.q)])}
        for name, actor in u.scene.actors.items():  # every object of the scene, by its name
            pose = actor.pose
            out[f"{name}_pose"] = np.concatenate([_np(pose.p), _np(pose.q)]).astype(np.float32)
        return out

    def _observation(self, obs: dict, images: bool = True) -> Observation:
        proprio = np.concatenate([_np(obs["agent"]["qpos"]), _np(obs["extra"]["tcp_pose"])]).astype(np.float32)
        fields: dict = {}
        if self.options.render and images:
            sensor = obs["sensor_data"][CAMERA]
            param = obs["sensor_param"][CAMERA]
            world2cam = np.eye(4)
            world2cam[:3, :] = _np(param["extrinsic_cv"])
            camera = CameraSpec(intrinsics=_np(param["intrinsic_cv"]).astype(np.float64),
                                cam2world=np.linalg.inv(world2cam))
            depth = _np(sensor["depth"])[..., 0].astype(np.float32) / 1000.0  # int16 millimetres
            seg = _np(sensor["segmentation"])[..., 0]
            fields = dict(rgb=_np(sensor["rgb"]).astype(np.uint8), depth=depth,
                          xyz=depth_to_xyz(depth, camera), robot_mask=np.isin(seg, self._robot_ids),
                          camera=camera)
        return Observation(proprio=proprio, instruction=self.instruction,
                           privileged=self.privileged(), **fields)
