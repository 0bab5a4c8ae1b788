"""One error tree: every exception class granpore defines derives from granpore.GranporeError
(and still from the builtin it always was, so ``except ValueError`` keeps working)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

import pytest

import granpore
from granpore import GranporeError


def granpore_exceptions() -> list[type[BaseException]]:
    """Every exception class defined in a module of the granpore package (found by walking
    the package, not from a list kept beside the code)."""
    found: dict[str, type[BaseException]] = {}
    for info in pkgutil.walk_packages(granpore.__path__, "granpore."):
        mod = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(mod, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == mod.__name__:
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return [found[k] for k in sorted(found)]


EXCEPTIONS = granpore_exceptions()
SCENE = Path(__file__).resolve().parents[1] / "data" / "scenes" / "hostun_phi039.toml"


def test_the_walk_finds_the_known_errors():
    names = {c.__name__ for c in EXCEPTIONS}
    assert {"SceneError", "DEMError", "TargetUnreachable", "NetworkError", "FitError",
            "PackingFileError", "OutputError", "UsageError"} <= names


@pytest.mark.parametrize("cls", [c for c in EXCEPTIONS if issubclass(c, Exception)],
                         ids=lambda c: c.__name__)
def test_every_error_is_a_granpore_error(cls):
    assert issubclass(cls, GranporeError)


def test_only_the_sigterm_signal_is_outside_the_tree():
    """The one BaseException that is not an Exception is the CLI's SIGTERM, which must stay a
    KeyboardInterrupt (handled like Ctrl-C), not an error."""
    outside = [c for c in EXCEPTIONS if not issubclass(c, Exception)]
    assert [c.__name__ for c in outside] == ["Terminated"]
    assert issubclass(outside[0], KeyboardInterrupt)


def test_builtin_bases_are_kept():
    from granpore.network.core import NetworkError
    from granpore.packing.dem_protocol import DEMError, TargetUnreachable
    from granpore.scene import SceneError

    assert issubclass(SceneError, ValueError) and issubclass(NetworkError, ValueError)
    assert issubclass(DEMError, RuntimeError) and issubclass(TargetUnreachable, DEMError)


def test_catching_the_base_catches_a_real_scene_error():
    with pytest.raises(GranporeError, match="packing.porosity"):
        granpore.load_scene(SCENE).replace(
            **{"packing.porosity": 1.5})
