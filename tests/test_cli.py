"""The command line: listings, and bad input answered with a clear message and exit code 2."""

import subprocess
import sys
import textwrap

import pytest

from harness.cli import main


def run_cli(capsys, *args):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_list_methods_tasks_suites(capsys):
    code, out, _ = run_cli(capsys, "list", "tasks")
    assert code == 0 and "maniskill/PickCube" in out and "robosuite/Lift" in out and "pick up" in out
    code, out, _ = run_cli(capsys, "list", "methods")
    assert code == 0 and "random" in out and "expert" in out
    code, out, _ = run_cli(capsys, "list", "suites")
    assert code == 0 and "smoke" in out and "simulation" in out
    code, out, _ = run_cli(capsys, "list", "corpora")
    assert code == 0 and "corpus/sim-pretrain" in out and "robosuite/PickPlaceMilk@sawyer" in out


@pytest.mark.parametrize("args,needle", [
    (["run", "--suite", "smok"], "did you mean 'smoke'"),
    (["run", "--suite", "smoke", "--profile", "smal"], "did you mean 'small'"),
    (["run", "--suite", "smoke", "--executor", "procss"], "did you mean 'process'"),
    (["run", "--suite", "missing.yaml"], "does not exist"),
    (["show", "no-such-run"], "no run folder"),
])
def test_bad_names_get_near_matches(capsys, tmp_path, args, needle):
    code, _, err = run_cli(capsys, *args, *(["--results-dir", str(tmp_path)] if args[0] in ("run", "show") else []))
    assert code == 2 and needle in err and "Traceback" not in err


def suite_file(tmp_path, body):
    p = tmp_path / "s.yaml"
    p.write_text(textwrap.dedent(body))
    return str(p)


def test_unknown_method_in_suite(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robosuite/Lift]
        methods: [{method: randon}]
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p, "--out", str(tmp_path / "r"))
    assert code == 2 and "unknown method 'randon'; did you mean 'random'" in err
    assert not (tmp_path / "r").exists(), "nothing may start before the plan is checked"


def test_unknown_task_in_suite(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robosuite/Lfit]
        methods: [random]
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p)
    assert code == 2 and "unknown task 'robosuite/Lfit'" in err and "robosuite/Lift" in err


def test_capability_mismatch_refused_before_work(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        capability: world_model
        tasks: [robosuite/Lift]
        methods: [random, expert]
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p, "--out", str(tmp_path / "r"))
    assert code == 2 and "method 'random' has capabilities ['policy']" in err and "'world_model'" in err
    assert not (tmp_path / "r").exists()


def test_unsupported_regime_refused(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robosuite/Lift]
        regimes: [ood-task]
        methods: [random]
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p)
    assert code == 2 and "supports none of the suite's regimes ['ood-task']" in err


def test_bad_method_config_field(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robosuite/Lift]
        methods: [{method: random, config: {chunks: 3}}]
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p)
    assert code == 2 and "unknown config field(s) ['chunks']" in err and "chunk" in err and str(p) in err


def test_malformed_yaml_via_cli(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robosuite/Lift]
        methods: [{method: random}]
        episodes: many
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p)
    assert code == 2 and f"{p}: field 'episodes': expected a positive integer, got 'many'" in err


def test_resume_into_folder_of_another_run_is_refused(capsys, tmp_path):
    from harness.store import RunStore

    RunStore.open(tmp_path / "r", {"suite": "other", "suite_version": 1, "suite_sha256": "x",
                                   "profile": "ci"}, {}).close()
    code, _, err = run_cli(capsys, "run", "--suite", "smoke", "--profile", "ci", "--out", str(tmp_path / "r"))
    assert code == 2 and "holds a different run" in err


def test_simulator_failure_names_the_missing_package(tmp_path):
    """A real SAPIEN start with no usable Vulkan driver (what a machine without Mesa 25 sees)."""
    import os

    env = {**os.environ, "VK_ICD_FILENAMES": str(tmp_path / "none.json")}
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [maniskill/PickCube]
        methods: [random]
        episodes: 1
    """)
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "run", "--suite", p, "--out", str(tmp_path / "r")],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert "mesa-vulkan-drivers" in proc.stderr and "bookworm-backports" in proc.stderr


def test_doctor_reports_a_broken_simulator_with_its_fix(tmp_path):
    import os

    env = {**os.environ, "VK_ICD_FILENAMES": str(tmp_path / "none.json")}
    proc = subprocess.run([sys.executable, "-m", "harness.cli", "doctor"], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 1
    lines = proc.stdout.splitlines()
    assert any(ln.startswith("[ok  ] mujoco-render") for ln in lines)
    i = next(i for i, ln in enumerate(lines) if ln.startswith("[FAIL] maniskill "))
    assert "fix:" in lines[i + 1] and "mesa-vulkan-drivers" in proc.stdout


def test_robocasa_tasks_say_what_is_missing_and_can_be_skipped(capsys, tmp_path):
    p = suite_file(tmp_path, """
        name: s
        version: 1
        tasks: [robocasa/OpenDrawer, robosuite/Lift]
        methods: [random]
        episodes: 1
    """)
    code, _, err = run_cli(capsys, "run", "--suite", p, "--out", str(tmp_path / "r"))
    assert code == 2 and "robocasa/OpenDrawer" in err and "download_kitchen_assets" in err
    assert "--skip-unavailable" in err and not (tmp_path / "r").exists()
    code, out, err = run_cli(capsys, "run", "--suite", p, "--out", str(tmp_path / "r"), "--skip-unavailable")
    assert code == 0 and "skipping 1 task(s)" in err and "robosuite/Lift" in out
