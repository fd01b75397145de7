"""openpi-remote and groot-remote against small local servers that speak the documented protocols
(tests/remote_fakes.py): the wire formats, one episode's requests, and every way a server can fail."""

import time

import msgpack
import numpy as np
import pytest

from harness.core.api import EE_CONTROL, Episode, Observation, TaskSpec
from harness.core.errors import ConfigError, RemotePolicyError, SimulatorUnavailable
from harness.core.geometry import CameraSpec
from methods.remote import groot_wire, openpi_wire
from methods.remote.groot import GrootConfig, GrootRemoteMethod
from methods.remote.openpi import OpenpiConfig, OpenpiRemoteMethod
from remote_fakes import FakeGroot, FakeOpenpi, free_port, groot_pack, groot_unpack, openpi_pack, openpi_unpack

pytestmark = pytest.mark.timeout(60)
DIM = 4


def spec(dim: int = DIM) -> TaskSpec:
    return TaskSpec(name="fake/Task", simulator="fake", robot="panda", instruction="pick the cube", horizon=20,
                    control="pd_joint_delta", action_dim=dim, action_low=-np.ones(dim, np.float32),
                    action_high=np.ones(dim, np.float32), control_dt=0.05, proprio_dim=9, image_size=(8, 8))


def obs(images: bool = True) -> Observation:
    rng = np.random.default_rng(0)
    cam = CameraSpec(np.eye(3), np.eye(4))
    return Observation(proprio=np.arange(9, dtype=np.float32), instruction="pick the cube",
                       rgb=rng.integers(0, 255, (8, 8, 3), dtype=np.uint8) if images else None,
                       depth=np.ones((8, 8), np.float32) if images else None, camera=cam if images else None)


def openpi_policy(port: int, **cfg):
    return OpenpiRemoteMethod(OpenpiConfig(port=port, retry_wait_s=0.0, **cfg)).policy(spec(), Episode(100000))


def groot_policy(port: int, **cfg):
    return GrootRemoteMethod(GrootConfig(port=port, retry_wait_s=0.0, **cfg)).policy(spec(), Episode(100000))


@pytest.fixture
def openpi_server():
    servers = []

    def make(reply, **kw):
        servers.append(FakeOpenpi(reply, **kw))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


@pytest.fixture
def groot_server():
    servers = []

    def make(reply):
        servers.append(FakeGroot(reply))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


# -- the wire formats ---------------------------------------------------------------------------------
def test_openpi_wire_is_openpis_layout_both_ways():
    msg = {"observation/image": np.arange(24, dtype=np.uint8).reshape(2, 4, 3),
           "observation/state": np.linspace(0, 1, 5, dtype=np.float32), "prompt": "go",
           "t": np.float32(2.5), "nested": {"a": np.zeros((0, 3), np.int16)}}
    # Ours -> the layout openpi reads: marker keys are msgpack bin, dtype its array-protocol string.
    raw = msgpack.unpackb(openpi_wire.pack(msg))
    assert raw["observation/image"] == {b"__ndarray__": True, b"data": msg["observation/image"].tobytes(),
                                        b"dtype": "|u1", b"shape": [2, 4, 3]}
    assert raw["t"] == {b"__npgeneric__": True, b"data": 2.5, b"dtype": "<f4"}  # (np.float64 is a float: native)
    back = openpi_unpack(openpi_wire.pack(msg))
    for ours, theirs in ((back, msg), (openpi_wire.unpack(openpi_pack(msg)), msg)):
        np.testing.assert_array_equal(ours["observation/image"], theirs["observation/image"])
        assert ours["observation/state"].dtype == np.float32 and ours["prompt"] == "go"
        assert ours["t"] == 2.5 and type(ours["t"]) is np.float32
        assert ours["nested"]["a"].shape == (0, 3) and ours["nested"]["a"].dtype == np.int16
    # A non-contiguous array travels in C order.
    a = np.arange(12, dtype=np.float32).reshape(3, 4).T
    np.testing.assert_array_equal(openpi_wire.unpack(openpi_wire.pack(a)), a)


@pytest.mark.parametrize("bad, why", [
    (b"\xc1\xc1garbage", "not msgpack"),
    (msgpack.packb({b"__ndarray__": True, b"data": bytes(7), b"dtype": "<f4", b"shape": [2]}), "not that many bytes"),
    (msgpack.packb({b"__ndarray__": True, b"data": bytes(8), b"shape": [2]}), "bad dtype"),
    (msgpack.packb({b"__ndarray__": True, b"data": bytes(8), b"dtype": "|O", b"shape": [1]}), "refused dtype"),
    (msgpack.packb({b"__ndarray__": True, b"data": bytes(8), b"dtype": "<f4", b"shape": "2"}), "bad shape"),
])
def test_openpi_wire_refuses_what_does_not_add_up(bad, why):
    with pytest.raises(ValueError, match=why):
        openpi_wire.unpack(bad)


def test_wire_formats_refuse_to_send_object_arrays():
    for pack in (openpi_wire.pack, groot_wire.pack):
        with pytest.raises(TypeError, match="object"):
            pack({"x": np.array([object()], dtype=object)})


def test_groot_wire_is_msgpack_numpys_layout_both_ways():
    msg = {"video": {"ego_view": np.arange(48, dtype=np.uint8).reshape(1, 1, 4, 4, 3)},
           "state": {"arm": np.ones((1, 1, 7), np.float32)}, "language": {"task": [["stack"]]}}
    back = groot_unpack(groot_wire.pack(msg))
    np.testing.assert_array_equal(back["video"]["ego_view"], msg["video"]["ego_view"])
    assert back["language"]["task"] == [["stack"]] and back["state"]["arm"].dtype == np.float32
    ours = groot_wire.unpack(groot_pack(msg))
    np.testing.assert_array_equal(ours["state"]["arm"], msg["state"]["arm"])
    # N1.6-era np.save maps, both ways.
    npy = msgpack.unpackb(groot_wire.pack({"a": np.eye(2)}, npy=True))
    assert npy["a"]["__ndarray_class__"] is True
    np.testing.assert_array_equal(groot_wire.unpack(groot_wire.pack({"a": np.eye(2)}, npy=True))["a"], np.eye(2))
    with pytest.raises(ValueError, match="only plain dtypes"):
        groot_wire.unpack(msgpack.packb({b"nd": True, b"type": "|O", b"kind": b"O", b"shape": [1], b"data": b"x"}))


def test_groot_wire_against_the_msgpack_numpy_package():
    mnp = pytest.importorskip("msgpack_numpy", reason="cross-check with the package GR00T pins (pip install msgpack-numpy)")
    msg = {"action.arm": np.arange(14, dtype=np.float32).reshape(1, 2, 7), "s": np.float32(1.5)}
    theirs = msgpack.unpackb(groot_wire.pack(msg), object_hook=mnp.decode, raw=False)
    np.testing.assert_array_equal(theirs["action.arm"], msg["action.arm"])
    assert theirs["s"] == np.float32(1.5)
    ours = groot_wire.unpack(msgpack.packb(msg, default=mnp.encode))
    np.testing.assert_array_equal(ours["action.arm"], msg["action.arm"])
    assert ours["s"] == np.float32(1.5) and ours["s"].dtype == np.float32


# -- openpi-remote ------------------------------------------------------------------------------------
def test_openpi_remote_episode_sends_the_mapped_observation_and_returns_the_chunk(openpi_server, monkeypatch):
    monkeypatch.setenv("OPENPI_KEY", "s3cret")
    server = openpi_server(lambda o: {"actions": np.full((10, DIM), 0.5), "server_timing": {"infer_ms": 1.0}},
                           metadata={"policy": "pi05_libero"}, api_key="s3cret")
    policy = openpi_policy(server.port, execute=5, token_env="OPENPI_KEY")
    policy.reset(obs())
    assert policy.metadata == {"policy": "pi05_libero"} and server.requests == []  # handshake only
    chunk = policy.act(obs())
    chunk = policy.act(obs())
    assert chunk.actions.shape == (5, DIM) and chunk.actions.dtype == np.float32 and chunk.control == "pd_joint_delta"
    assert chunk.dt == pytest.approx(0.05) and np.all(chunk.actions == 0.5)
    sent = server.requests[0]
    assert set(sent) == {"observation/image", "observation/state", "prompt"} and sent["prompt"] == "pick the cube"
    assert sent["observation/image"].dtype == np.uint8 and sent["observation/image"].shape == (8, 8, 3)
    np.testing.assert_array_equal(sent["observation/state"], np.arange(9, dtype=np.float32))
    assert server.headers == ["Api-Key s3cret"] and server.connections == 1  # one connection for the episode
    assert policy.episode_info()["requests"] == 2 and policy.episode_info()["server"] == f"ws://127.0.0.1:{server.port}"


def test_openpi_remote_ee_pose_rows_and_proprio_slices(openpi_server):
    server = openpi_server(lambda o: {"actions": np.zeros((3, 7))})
    policy = openpi_policy(server.port, control=EE_CONTROL, steps_per_row=2,
                           obs_keys={"proprio[0:7]": "state/arm", "proprio[7:]": "state/gripper",
                                     "camera.intrinsics": "K"})
    chunk = policy.act(obs())
    assert chunk.control == EE_CONTROL and chunk.actions.shape == (3, 7) and chunk.dt == pytest.approx(0.1)
    sent = server.requests[0]
    assert sent["state/arm"].shape == (7,) and sent["state/gripper"].tolist() == [7.0, 8.0]
    np.testing.assert_array_equal(sent["K"], np.eye(3))


def test_openpi_remote_server_down_is_refused_naming_the_address_after_the_retries():
    port = free_port()
    policy = openpi_policy(port, retries=2)
    with pytest.raises(RemotePolicyError) as err:
        policy.reset(obs())
    assert err.value.reason == f"openpi-remote: connection refused to ws://127.0.0.1:{port} (3 tries)"
    assert policy.info["retries"] == 2
    assert not isinstance(err.value, SimulatorUnavailable)  # the runner's "stop the run" kind


def test_openpi_remote_slow_server_times_out_and_is_retried_on_a_fresh_connection(openpi_server):
    server = openpi_server(lambda o: ("sleep", 1.0, {"actions": np.zeros((2, DIM))}))
    policy = openpi_policy(server.port, timeout_s=0.3, retries=1)
    t0 = time.monotonic()
    with pytest.raises(RemotePolicyError, match=r"timeout after 0\.3 s waiting for ws://127\.0\.0\.1:\d+'s reply "
                                                r"\(2 tries\)"):
        policy.act(obs())
    assert time.monotonic() - t0 < 2.0  # two 0.3 s waits, not the server's 1 s
    time.sleep(1.2)  # let the fake finish its late answers
    assert server.connections == 2 and len(server.requests) == 2


@pytest.mark.parametrize("reply, message", [
    (b"\x92not msgpack at all", "malformed reply from ws://127.0.0.1:{port}: not msgpack"),
    ("Traceback (most recent call last):\n  File \"serve.py\"\nValueError: boom\n",
     "server error from ws://127.0.0.1:{port}: ValueError: boom"),
    ({"action": np.zeros((4, DIM))}, "malformed reply from ws://127.0.0.1:{port}: no 'actions' (keys: ['action'])"),
    ({"actions": "forward"}, "'actions' is str, not a numeric array"),
    ({"actions": np.zeros((4, DIM + 1))}, "wrong action shape from ws://127.0.0.1:{port}: ['actions'] give rows of "
                                          "shape (4, 5); the task takes (T >= 1, 4)"),
    ({"actions": np.zeros((2, 4, DIM))}, "wrong action shape"),
    ({"actions": np.full((4, DIM), np.nan)}, "not finite"),
    ([1, 2, 3], "malformed reply from ws://127.0.0.1:{port}: a list, not a map"),
])
def test_openpi_remote_bad_replies_raise_at_once_naming_the_reason(openpi_server, reply, message):
    server = openpi_server(lambda o: reply)
    policy = openpi_policy(server.port, retries=3)
    with pytest.raises(RemotePolicyError) as err:
        policy.act(obs())
    assert message.format(port=server.port) in err.value.reason and err.value.reason.startswith("openpi-remote: ")
    assert len(server.requests) == 1  # a bad reply would come back the same: never retried
    if isinstance(reply, str):
        assert "Traceback" in err.value.detail and "Traceback" in str(err.value)


def test_openpi_remote_reconnects_after_the_server_closed_on_an_error(openpi_server):
    answers = iter(["ValueError: once\n", {"actions": np.zeros((1, DIM))}])
    server = openpi_server(lambda o: next(answers))
    policy = openpi_policy(server.port)
    with pytest.raises(RemotePolicyError, match="once"):
        policy.act(obs())
    assert policy.act(obs()).actions.shape == (1, DIM) and server.connections == 2


def test_a_mapped_field_the_observation_lacks_is_refused_before_any_request(openpi_server):
    server = openpi_server(lambda o: {"actions": np.zeros((1, DIM))})
    policy = openpi_policy(server.port)
    with pytest.raises(ConfigError) as err:
        policy.reset(obs(images=False))
    msg = str(err.value)
    assert "obs_keys maps 'rgb'" in msg and "drop 'rgb' from obs_keys" in msg and "['proprio', 'instruction']" in msg
    assert server.connections == 0  # nothing reached the server


def test_config_mistakes_are_plan_time_problems_and_refused_by_policy():
    bad = OpenpiRemoteMethod(OpenpiConfig(obs_keys={"rbg": "observation/image", "privileged": "x",
                                                    "proprio": "observation/image"}, port=70000, timeout_s=0))
    problems = bad.config_problems()  # what runner.plan() reports before any simulator starts
    assert any("'rbg' is not an Observation field" in p for p in problems)
    assert any("'privileged' is not an Observation field" in p for p in problems)
    assert any("several fields map to the server key(s) ['observation/image']" in p for p in problems)
    assert any(p.startswith("port 70000") for p in problems) and any(p.startswith("timeout_s 0") for p in problems)
    with pytest.raises(ConfigError, match="rbg"):
        bad.policy(spec(), Episode(0))
    unset = OpenpiRemoteMethod(OpenpiConfig(token_env="NO_SUCH_TOKEN_VAR_X")).config_problems()
    assert unset == ["token_env names $NO_SUCH_TOKEN_VAR_X, which is not set: export NO_SUCH_TOKEN_VAR_X=<the "
                     "server's token>"]
    assert OpenpiRemoteMethod().config_problems() == [] and GrootRemoteMethod().config_problems() == []
    nested = GrootRemoteMethod(GrootConfig(obs_keys={"rgb": "ego_view"})).config_problems()
    assert nested and "'<modality>.<key>'" in nested[0]
    with pytest.raises(ConfigError, match="control 'joint_vel'"):
        OpenpiRemoteMethod(OpenpiConfig(port=1, control="joint_vel")).policy(spec(), Episode(0))


def test_each_policy_holds_its_own_connection(openpi_server):
    server = openpi_server(lambda o: {"actions": np.zeros((1, DIM))})
    method = OpenpiRemoteMethod(OpenpiConfig(port=server.port))
    a, b = method.policy(spec(), Episode(1)), method.policy(spec(), Episode(2))
    a.act(obs()), b.act(obs()), a.act(obs())
    assert server.connections == 2 and a.ws is not b.ws and not hasattr(method, "ws")
    a.close(), b.close()


# -- groot-remote -------------------------------------------------------------------------------------
def test_groot_remote_nested_episode(groot_server, monkeypatch):
    monkeypatch.setenv("GROOT_TOKEN", "tok")
    reply = [{"arm": np.ones((1, 16, 3), np.float32), "gripper": np.full((1, 16, 1), -1, np.float32)}, {}]
    server = groot_server(lambda r: reply)
    policy = groot_policy(server.port, token_env="GROOT_TOKEN", action_keys=("arm", "gripper"), execute=8,
                          obs_keys={"rgb": "video.ego_view", "proprio[0:7]": "state.arm",
                                    "proprio[7:9]": "state.gripper",
                                    "instruction": "language.annotation.human.task_description"})
    policy.reset(obs())
    chunk = policy.act(obs())
    assert chunk.actions.shape == (8, DIM) and chunk.actions[0].tolist() == [1, 1, 1, -1]
    req = server.requests[0]
    assert req["endpoint"] == "get_action" and req["api_token"] == "tok" and req["data"]["options"] is None
    o = req["data"]["observation"]
    assert o["video"]["ego_view"].shape == (1, 1, 8, 8, 3) and o["video"]["ego_view"].dtype == np.uint8
    assert o["state"]["arm"].shape == (1, 1, 7) and o["state"]["gripper"].dtype == np.float32
    assert o["language"] == {"annotation.human.task_description": [["pick the cube"]]}


def test_groot_remote_flat_layout_and_an_older_servers_bare_action_map(groot_server):
    server = groot_server(lambda r: {"action.joints": np.zeros((16, DIM), np.float32)})
    policy = groot_policy(server.port, layout="flat", npy=True,
                          obs_keys={"rgb": "video.ego_view", "proprio": "state.joints", "instruction": "task"})
    assert policy.act(obs()).actions.shape == (16, DIM)
    o = server.requests[0]["data"]["observation"]
    assert o["task"] == ["pick the cube"] and o["video.ego_view"]["__ndarray_class__"] is True  # np.save maps


def test_groot_remote_server_down_is_refused_naming_the_address():
    port = free_port()
    with pytest.raises(RemotePolicyError) as err:
        groot_policy(port, retries=1).act(obs())
    assert err.value.reason == f"groot-remote: connection refused to tcp://127.0.0.1:{port} (2 tries)"


def test_groot_remote_slow_server_times_out_then_a_fresh_socket_works(groot_server):
    answers = iter([("sleep", 0.8, [{"a": np.zeros((1, 2, DIM), np.float32)}, {}]),
                    [{"a": np.ones((1, 2, DIM), np.float32)}, {}]])
    server = groot_server(lambda r: next(answers))
    policy = groot_policy(server.port, timeout_s=0.3)
    with pytest.raises(RemotePolicyError, match=r"groot-remote: timeout after 0\.3 s waiting for tcp://"):
        policy.act(obs())
    assert policy.sock is None  # the stuck REQ socket was dropped
    policy2 = groot_policy(server.port, timeout_s=3.0)
    assert np.all(policy2.act(obs()).actions == 1)


@pytest.mark.parametrize("reply, message", [
    ({"error": "Unauthorized: Invalid API token"}, "server error from tcp://127.0.0.1:{port}: Unauthorized"),
    (b"ERROR", "server error from tcp://127.0.0.1:{port}: it answered b'ERROR'"),
    (b"\xc1", "malformed reply from tcp://127.0.0.1:{port}: not msgpack"),
    ("ok", "malformed reply from tcp://127.0.0.1:{port}: a str, not an action map"),
    ([{"a": np.zeros((1, 2, DIM + 2), np.float32)}, {}], "wrong action shape"),
    ([{"a": np.zeros((2, 2, DIM), np.float32)}, {}], "expected (T, D) or (1, T, D)"),
])
def test_groot_remote_bad_replies(groot_server, reply, message):
    server = groot_server(lambda r: reply)
    with pytest.raises(RemotePolicyError) as err:
        groot_policy(server.port, retries=2).act(obs())
    assert message.format(port=server.port) in err.value.reason and len(server.requests) == 1


# -- what the runner does with it ---------------------------------------------------------------------
def test_a_run_logs_each_episode_of_a_down_server_as_failed_with_the_reason_and_goes_on(tmp_path):
    """A real run (ManiSkill PickCube, 2 episodes) of openpi-remote pointed at a closed port: each episode is
    logged in episodes.jsonl as failed, its failure naming the refused connection and the tries; none raised,
    and the run finishes (the same command again does no work)."""
    import json

    from harness.runner import RunOptions, run

    port = free_port()
    suite = tmp_path / "remote.yaml"
    suite.write_text(f"""name: remote-down
version: 1
description: openpi-remote against a server that is not there
capability: policy
tasks: [maniskill/PickCube]
regimes: [id]
methods:
  - {{method: openpi-remote, label: openpi (down), config: {{port: {port}, timeout_s: 1.0, retries: 1,
     retry_wait_s: 0.01}}}}
episodes: 2
image_size: [32, 32]
seeds: {{train_start: 0, test_start: 100000}}
default_profile: ci
profiles:
  ci: {{}}
""")
    opts = RunOptions(suite=str(suite), profile="ci", out=tmp_path / "run", cache_dir=tmp_path / "cache", quiet=True)
    summary = run(opts)
    assert not summary.errors
    records = [json.loads(line) for line in (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 2 and not any(r["success"] for r in records)
    for r in records:
        assert r["failure"] == "remote_error" and r["steps"] == 0
        assert r["fault"].startswith("openpi-remote: connection refused to ws://127.0.0.1:") and "(2 tries)" in r["fault"]
    assert run(opts).ran == 0
