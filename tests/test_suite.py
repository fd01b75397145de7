import textwrap

import pytest

from harness.catalog import SUITES
from harness.core.errors import ConfigError
from harness.suite import load_suite, resolve

GOOD = """
name: t
version: 2
tasks: [maniskill/PickCube]
methods:
  - {method: random, label: R}
episodes: 4
profiles:
  ci: {episodes: 2}
  small: {episodes: 3}
"""


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_builtin_smoke_suite_loads_every_profile():
    spec = load_suite(SUITES.get("smoke"))
    assert spec.name == "smoke" and spec.version == 1
    for prof in ("ci", "small", "paper"):
        r = resolve(spec, prof)
        assert set(r.tasks) == {"maniskill/PickCube", "robosuite/Lift"}
    assert resolve(spec, None).profile == "small"


def test_profile_overrides_and_seeds(tmp_path):
    spec = load_suite(write(tmp_path, GOOD))
    r = resolve(spec, "ci")
    assert r.episodes == 2 and r.test_seeds() == [100000, 100001]


def test_unknown_profile_names_near_match(tmp_path):
    spec = load_suite(write(tmp_path, GOOD))
    with pytest.raises(ConfigError, match="no profile 'smal'; did you mean 'small'"):
        resolve(spec, "smal")


@pytest.mark.parametrize("text,field", [
    (GOOD.replace("version: 2", "version: two"), "'version'"),
    (GOOD.replace("episodes: 4", "episodes: -1"), "'episodes'"),
    (GOOD.replace("tasks: [maniskill/PickCube]", "tasks: maniskill/PickCube"), "'tasks'"),
    (GOOD.replace("{method: random, label: R}", "{method: 7}"), "'methods[0].method'"),
    (GOOD.replace("{method: random, label: R}", "{method: random, lable: R}"), "did you mean 'label'"),
    (GOOD.replace("ci: {episodes: 2}", "ci: {epsiodes: 2}"), "profiles.ci"),
    (GOOD.replace("  small: {episodes: 3}", "  huge: {episodes: 3}"), "'profiles.huge'"),
    (GOOD.replace("name: t", "nmae: t"), "did you mean 'name'"),
    (GOOD + "seeds: {train_start: 0, test_start: 1}\n" + "", None),
])
def test_malformed_suite_names_file_and_field(tmp_path, text, field):
    p = write(tmp_path, text)
    if field is None:  # a valid file: overlapping seeds only matter once demos exist
        load_suite(p)
        return
    with pytest.raises(ConfigError) as e:
        load_suite(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_overlapping_train_and_test_seeds_are_refused(tmp_path):
    text = GOOD.replace("ci: {episodes: 2}", "ci: {episodes: 2, demos: 10}") + \
        "seeds: {train_start: 0, test_start: 5}\n"
    with pytest.raises(ConfigError, match="overlap"):
        load_suite(write(tmp_path, text))


def test_invalid_yaml_names_file(tmp_path):
    p = write(tmp_path, "name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_suite(p)


def test_missing_required_field(tmp_path):
    p = write(tmp_path, "name: t\nversion: 1\ntasks: [a]\n")
    with pytest.raises(ConfigError, match="missing required field 'methods'"):
        load_suite(p)
