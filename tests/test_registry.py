import pytest

from harness.catalog import METHODS, SUITES, TASKS
from harness.core.api import Method
from harness.core.registry import DuplicateNameError, Registry, UnknownNameError


class Base:
    pass


class Good(Base):
    pass


def test_lazy_entry_is_not_imported_until_used():
    reg = Registry("thing", base=Base)
    reg.register("lazy", "no_such_module_anywhere:Thing")
    assert reg.names() == ["lazy"]  # listing does not import
    with pytest.raises(ImportError, match="no_such_module_anywhere"):
        reg.get("lazy")


def test_lazy_entry_resolves_module_attr():
    reg = Registry("thing", base=Base)
    reg.register("good", f"{__name__}:Good")
    assert reg.get("good") is Good


def test_duplicate_names_are_refused():
    reg = Registry("thing")
    reg.register("a", Good)
    with pytest.raises(DuplicateNameError, match="already registered"):
        reg.register("a", Good)


def test_base_class_is_checked():
    reg = Registry("thing", base=Base)
    reg.register("bad", int)
    with pytest.raises(TypeError, match="not a subclass of Base"):
        reg.get("bad")


def test_unknown_name_suggests_near_matches():
    with pytest.raises(UnknownNameError, match="did you mean 'expert'"):
        METHODS.get("exprt")
    with pytest.raises(UnknownNameError, match="maniskill/PickCube"):
        TASKS.get("PickCube")
    with pytest.raises(UnknownNameError, match="'smoke'"):
        SUITES.get("smoek")


def test_decorator_registers():
    reg = Registry("thing", base=Base)

    @reg.decorator("deco")
    class Deco(Base):
        pass

    assert reg.get("deco") is Deco


def test_builtin_registries_resolve():
    for name in METHODS.names():
        assert issubclass(METHODS.get(name), Method)
    for name in TASKS.names():
        assert TASKS.get(name).name == name
    assert "smoke" in SUITES


def test_entry_point_plugins_are_loaded(monkeypatch):
    from importlib.metadata import EntryPoint

    import harness.core.registry as registry_mod

    ep = EntryPoint(name="plugin-method", value="methods.reference.random_policy:RandomMethod",
                    group="harness.methods")
    monkeypatch.setattr(registry_mod, "entry_points",
                        lambda group: [ep] if group == "harness.methods" else [])
    reg = Registry("method", base=Method, entry_point_group="harness.methods")
    assert "plugin-method" in reg.names()
    assert reg.get("plugin-method").name == "random"
