"""`harness serve`: a harness policy behind openpi's websocket protocol, so a robot running openpi's own
client (openpi_client.WebsocketClientPolicy) drives it as it would a pi0 server.

    on connect   -> msgpack metadata: method, config, checkpoint, task, control, action_dim, obs_keys, ...
    each request <- msgpack observation map (openpi keys, mapped back to an Observation by `obs_keys`)
                 -> msgpack {"actions": (T, D) float32, "control": ..., "dt": ...}
    a bad request or a policy that raises -> a text frame saying why; the connection stays open

One Policy per connection (openpi's client.reset() sends nothing, so a connection is an episode): it is
made, and reset, on the connection's first observation, and again on a request with "harness/reset":
true. Policies of all connections act one at a time under one lock (methods are not made thread-safe).
Loopback only unless a token is given; clients send it as openpi's api_key (`Authorization: Api-Key T`).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from http import HTTPStatus
from pathlib import Path
from typing import Any, Callable

import numpy as np

from harness.core.api import Episode, Method, Observation, Policy, TaskSpec
from harness.core.errors import ConfigError
from harness.core.geometry import CameraSpec, depth_to_xyz
from harness.core.identity import config_dict
from methods.remote import openpi_wire

# The server key of each Observation field (the inverse is applied to requests); openpi's LIBERO names.
SERVE_OBS_KEYS = {"rgb": "observation/image", "proprio": "observation/state", "instruction": "prompt",
                  "depth": "observation/depth", "xyz": "observation/xyz", "robot_mask": "observation/robot_mask",
                  "camera.intrinsics": "observation/camera/intrinsics",
                  "camera.cam2world": "observation/camera/cam2world"}
RESET_KEY = "harness/reset"
TOKEN_ENV = "HARNESS_SERVE_TOKEN"


@dataclass(frozen=True)
class ServeOptions:
    method: str
    checkpoint: Path | None = None
    task: str | None = None  # default: the task a per-task checkpoint was trained on
    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = None
    config: dict = field(default_factory=dict)  # an overlay on the method's (or checkpoint's) config
    obs_keys: dict = field(default_factory=dict)  # overrides of SERVE_OBS_KEYS, field -> key
    seed: int = 100000  # the i-th policy made (per connection or reset) draws from seed + i


class BadRequest(ValueError):
    """A request that cannot be read as an observation; answered, and the connection goes on."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name other than localhost may resolve to anything


def check_bind(host: str, token: str | None) -> None:
    if not is_loopback(host) and not token:
        raise ConfigError(f"--host {host} is not loopback: anyone who reaches it could drive the policy; give "
                          f"--token T (or ${TOKEN_ENV}) and have clients send it (openpi: "
                          "WebsocketClientPolicy(host, port, api_key=T))")


def load_method(name: str, checkpoint: Path | None, overlay: dict) -> tuple[Method, dict]:
    """The method, restored from a run's trained folder (RUN/artifacts/train-<id>, whose trained.json names
    the method and its config) or from any folder its `load` reads; (method, trained.json or {})."""
    from harness.catalog import METHODS

    cls = METHODS.get(name)
    meta: dict = {}
    cfg = dict(overlay)
    if checkpoint is not None:
        checkpoint = Path(checkpoint)
        if not checkpoint.is_dir():
            raise ConfigError(f"--checkpoint {checkpoint}: no such folder (a run's artifacts/train-<id>/)")
        trained = checkpoint / "trained.json"
        if trained.is_file():
            meta = json.loads(trained.read_text())
            if meta.get("method") != name:
                raise ConfigError(f"--checkpoint {checkpoint} holds method {meta.get('method')!r}, not {name!r}")
            cfg = {**meta.get("config", {}), **overlay}
    elif cls.needs_training:
        raise ConfigError(f"method {name!r} needs training: give --checkpoint RUN/artifacts/train-<id> "
                          "(a run's trained folder)")
    try:
        method = cls(cls.Config(**cfg))
    except TypeError as e:
        raise ConfigError(f"method {name!r}: config {cfg}: {e}") from None
    if method.uses_privileged():
        raise ConfigError(f"method {name!r} acts on privileged simulator state (the scripted expert), which a "
                          "served robot does not have; serve a learned method or `random`")
    if checkpoint is not None:
        method.load(checkpoint)
    return method, meta


def task_spec(name: str, image_size: tuple[int, int] | None = None) -> TaskSpec:
    """A registered task's TaskSpec (its simulator is built once for it, then closed)."""
    from harness.catalog import TASKS
    from tasks.base import TaskOptions

    cls = TASKS.get(name)  # an unknown name fails here, with near matches
    task = cls(TaskOptions(**({"image_size": tuple(image_size)} if image_size else {})))
    try:
        return task.spec
    finally:
        task.close()


class PolicyServer:
    def __init__(self, method: Method, spec: TaskSpec, host: str = "127.0.0.1", port: int = 8000,
                 token: str | None = None, obs_keys: dict | None = None, seed: int = 100000,
                 checkpoint: Path | None = None, log: Callable[[str], None] | None = None) -> None:
        check_bind(host, token)
        keys = {**SERVE_OBS_KEYS, **(obs_keys or {})}
        unknown = sorted(set(keys) - set(SERVE_OBS_KEYS))
        if unknown:
            raise ConfigError(f"obs key(s) for {unknown}: not Observation fields; map {sorted(SERVE_OBS_KEYS)}")
        self.method, self.spec, self.host, self.port, self.token = method, spec, host, port, token
        shared = sorted({k for k in keys.values() if list(keys.values()).count(k) > 1})
        if shared:
            raise ConfigError(f"obs key(s) {shared} name several Observation fields; give each field its own key")
        self.fields = {key: f for f, key in keys.items()}  # server key -> Observation field
        self.seed, self.checkpoint = seed, checkpoint
        self.log = log or (lambda m: print(m, file=sys.stderr, flush=True))
        self.lock = threading.Lock()  # one act at a time, over all connections
        self.episodes = 0  # policies made so far: policy i draws from seed + i
        self.server = None
        self.thread: threading.Thread | None = None

    @property
    def metadata(self) -> dict:
        s, m = self.spec, self.method
        return json.loads(json.dumps({
            "server": "pointaction-bench harness serve", "method": m.name, "config": config_dict(m.config),
            "checkpoint": None if self.checkpoint is None else str(self.checkpoint),
            "task": s.name, "instruction": s.instruction, "control": s.control, "action_dim": s.action_dim,
            "action_low": s.action_low.tolist(), "action_high": s.action_high.tolist(), "control_dt": s.control_dt,
            "proprio_dim": s.proprio_dim, "image_size": list(s.image_size),
            "obs_keys": {f: k for k, f in self.fields.items()}, "reset_key": RESET_KEY,
            "reply": "actions (T, D) float32 in `control` (the task's, or ee_pose: 7 values), one row per dt"},
            default=str))

    # -- running -----------------------------------------------------------------------------
    def bind(self) -> tuple[str, int]:
        from websockets.sync.server import serve

        self.server = serve(self._handler, self.host, self.port, compression=None, max_size=None,
                            process_request=self._process_request)
        self.port = self.server.socket.getsockname()[1]  # port 0: the one the system chose
        return self.host, self.port

    def serve_forever(self) -> None:
        if self.server is None:
            self.bind()
        self.log(f"serving {self.method.name} on ws://{self.host}:{self.port} for {self.spec.name}"
                 + (" (token required)" if self.token else ""))
        self.server.serve_forever()

    def start(self) -> tuple[str, int]:
        """Serve from a background thread; returns (host, port)."""
        where = self.bind()
        self.thread = threading.Thread(target=self.serve_forever, daemon=True, name="harness-serve")
        self.thread.start()
        return where

    def close(self) -> None:
        if self.server is not None:
            self.server.shutdown()
        if self.thread is not None:
            self.thread.join(timeout=10)

    # -- one connection ----------------------------------------------------------------------
    def _process_request(self, connection, request):
        if request.path == "/healthz":
            return connection.respond(HTTPStatus.OK, "OK\n")
        if self.token:
            sent = request.headers.get("Authorization", "")
            if not hmac.compare_digest(sent.encode(), f"Api-Key {self.token}".encode()):
                return connection.respond(HTTPStatus.UNAUTHORIZED, "harness serve: missing or wrong api key; send "
                                          "the header `Authorization: Api-Key <token>` (openpi: api_key=...)\n")
        return None

    def _handler(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        policy: Policy | None = None
        try:
            ws.send(openpi_wire.pack(self.metadata))
            for frame in ws:
                t0 = time.monotonic()
                try:
                    obs, fresh = self.decode(frame)
                except BadRequest as e:
                    ws.send(f"harness serve: bad request: {e}")
                    continue
                try:
                    with self.lock:
                        if policy is None or fresh:
                            policy = self.method.policy(self.spec, Episode(self.seed + self.episodes))
                            self.episodes += 1
                            policy.reset(obs)
                        chunk = policy.act(obs)
                except Exception:
                    policy = None  # its state is unknown now: the next request starts a fresh one
                    ws.send(f"harness serve: {self.method.name} raised (its episode ends; the next request "
                            f"starts a fresh policy):\n{traceback.format_exc(limit=8)}")
                    continue
                ws.send(openpi_wire.pack({"actions": chunk.actions, "control": chunk.control, "dt": chunk.dt,
                                          "server_timing": {"infer_ms": (time.monotonic() - t0) * 1000}}))
        except ConnectionClosed:
            pass

    def decode(self, frame: Any) -> tuple[Observation, bool]:
        """A request as an Observation (and whether it asks for a fresh policy); BadRequest says why not."""
        if isinstance(frame, str):
            raise BadRequest("a text frame; send the observation as a msgpack binary frame")
        try:
            req = openpi_wire.unpack(frame)
        except ValueError as e:
            raise BadRequest(str(e)) from None
        if not isinstance(req, dict):
            raise BadRequest(f"a msgpack {type(req).__name__}; send a map of observation keys")
        got: dict[str, Any] = {}
        for key, name in self.fields.items():
            if key in req:
                got[name] = _field(name, key, req[key])
        s, proprio_key = self.spec, next(k for k, f in self.fields.items() if f == "proprio")
        if "proprio" not in got:
            raise BadRequest(f"no {proprio_key!r} (proprio, {s.proprio_dim} float values); the request has "
                             f"{sorted(map(str, req))}")
        if got["proprio"].shape != (s.proprio_dim,):
            raise BadRequest(f"{proprio_key!r} has shape {got['proprio'].shape}; {s.name} has {s.proprio_dim} values")
        if type(self.method).needs_images and "rgb" not in got:
            rgb_key = next(k for k, f in self.fields.items() if f == "rgb")
            raise BadRequest(f"no {rgb_key!r} (rgb, uint8 (H, W, 3)), which {self.method.name} reads")
        cam = (CameraSpec(got.pop("camera.intrinsics"), got.pop("camera.cam2world"))
               if "camera.intrinsics" in got and "camera.cam2world" in got else None)
        got = {k: v for k, v in got.items() if not k.startswith("camera.")}
        if "xyz" not in got and "depth" in got and cam is not None:
            got["xyz"] = depth_to_xyz(got["depth"], cam).astype(np.float32)  # as the tasks make it
        obs = Observation(proprio=got.pop("proprio"), instruction=got.pop("instruction", s.instruction),
                          camera=cam, **got)
        reset = req.get(RESET_KEY, False)
        if not isinstance(reset, bool):
            raise BadRequest(f"{RESET_KEY!r} is a {type(reset).__name__}; send true to start a fresh episode, or false")
        return obs, reset


# Each field's dtype and shape, (None: any length) -- what an Observation holds.
_SHAPES = {"proprio": (np.float32, (None,)), "rgb": (np.uint8, (None, None, 3)), "depth": (np.float32, (None, None)),
           "xyz": (np.float32, (None, None, 3)), "robot_mask": (bool, (None, None)),
           "camera.intrinsics": (np.float64, (3, 3)), "camera.cam2world": (np.float64, (4, 4))}

_FINITE = ("proprio", "camera.intrinsics", "camera.cam2world")


def _field(name: str, key: str, value: Any) -> Any:
    if name == "instruction":
        if not isinstance(value, str):
            raise BadRequest(f"{key!r} (instruction) is a {type(value).__name__}, not a string")
        return value
    dtype, shape = _SHAPES[name]
    if isinstance(value, list):
        try:
            value = np.asarray(value)
        except (ValueError, TypeError):  # ragged nesting: [0.0, []]
            raise BadRequest(f"{key!r} ({name}) is a ragged list, not an array of numbers") from None
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiub":
        raise BadRequest(f"{key!r} ({name}) is a {type(value).__name__}, not a numeric array")
    if value.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, value.shape)):
        want = "(" + ", ".join("N" if n is None else str(n) for n in shape) + ")"
        raise BadRequest(f"{key!r} ({name}) has shape {value.shape}; expected {want}")
    if name == "rgb" and value.dtype != np.uint8:
        raise BadRequest(f"{key!r} (rgb) is {value.dtype}; send uint8 images")
    # xyz and depth may hold NaN where a pixel has no point; the state and the cameras may not
    if name in _FINITE and not np.isfinite(value).all():
        raise BadRequest(f"{key!r} ({name}) holds NaN or infinite values")
    return np.array(value, dtype=dtype)  # a writable copy: the wire's arrays are read-only views


def serve(opts: ServeOptions, log: Callable[[str], None] | None = None) -> None:
    """`harness serve`: refuse an open bind without a token before loading anything, then serve forever."""
    check_bind(opts.host, opts.token)
    from harness.catalog import TASK_GROUPS

    method, meta = load_method(opts.method, opts.checkpoint, opts.config)
    task = opts.task or meta.get("task")
    if not task or task in TASK_GROUPS:
        raise ConfigError("give --task NAME, a registered task (`harness list tasks`): the policy is made for its "
                          "TaskSpec" + (f"; the checkpoint was trained on the set {task!r}" if task else ""))
    spec = task_spec(task, meta.get("image_size"))
    PolicyServer(method, spec, opts.host, opts.port, opts.token, opts.obs_keys, opts.seed, opts.checkpoint,
                 log).serve_forever()
