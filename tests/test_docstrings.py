"""Every public function, method and class of the installed package documents its parameters.

In the spirit of python-control's ``tests/docstrings_test.py``: walk every module of ``pin_env`` (the wheel,
``pin_env.agents`` included), take each public callable *defined* there (not re-exported), and check that its
numpydoc ``Parameters`` section names each of its parameters. A class documents its constructor's parameters in
the class docstring (numpydoc convention) or in ``__init__``'s own docstring. A method that overrides a base
class from another package (Gymnasium's ``step``, SB3's ``forward``) inherits that interface's documentation.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest
import tomllib

import pin_env

ROOT = Path(__file__).resolve().parents[1]


def _mapped_packages() -> list[str]:
    """The subpackages of pin_env whose folders live elsewhere ([tool.setuptools.package-dir]: pin_env.agents)."""
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return sorted(tomllib.load(fh)["tool"]["setuptools"].get("package-dir", {}))


def _modules():
    names = ["pin_env"]
    roots = [("pin_env", pin_env.__path__)]
    for package in _mapped_packages():
        names.append(package)
        roots.append((package, importlib.import_module(package).__path__))
    for prefix, path in roots:
        for info in pkgutil.walk_packages(path, prefix + "."):
            if info.name.rsplit(".", 1)[-1].startswith("_") or info.name.endswith("__main__"):
                continue
            names.append(info.name)
    return sorted(set(names))


def _documented_names(doc: str) -> set[str] | None:
    """Parameter names listed in the numpydoc ``Parameters`` section of ``doc``; None when there is none."""
    lines = inspect.cleandoc(doc).splitlines()
    for i in range(len(lines) - 1):
        if lines[i].strip() in ("Parameters", "Other Parameters") and set(lines[i + 1].strip()) == {"-"}:
            break
    else:
        return None
    names: set[str] = set()
    heading = re.compile(r"^[A-Z][A-Za-z ]+$")
    for j in range(i + 2, len(lines)):
        line = lines[j]
        if j + 1 < len(lines) and heading.match(line.strip()) and set(lines[j + 1].strip()) == {"-"}:
            if line.strip() != "Other Parameters":
                break
            continue
        if line and not line[0].isspace() and not set(line.strip()) == {"-"}:
            head = line.split(" : ")[0] if " : " in line else line.strip()
            for name in head.split(","):
                names.add(name.strip().lstrip("*"))
    return names


def _parameters(obj) -> list[str]:
    # the parameters the function declares: an environment's __init__ shows its **options spelled out as the
    # EnvOptions arguments (a __signature__ of its own), which EnvOptions' docstring documents
    if "__signature__" in vars(obj) and hasattr(obj, "__wrapped__"):
        obj = obj.__wrapped__
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [name for name, p in sig.parameters.items() if name not in ("self", "cls") and not name.startswith("_")]


def _overrides_foreign(cls, name: str) -> bool:
    """True when ``name`` overrides a method of a base class outside pin_env (Gymnasium's ``step``, SB3's
    ``forward``, ...): that base documents the interface."""
    return any(
        name in vars(base) and not base.__module__.startswith("pin_env")
        for base in cls.__mro__[1:]
        if base is not object
    )


def _public_callables():
    seen = set()
    for modname in _modules():
        module = importlib.import_module(modname)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != modname:
                continue
            if inspect.isfunction(obj):
                key = f"{modname}.{name}"
                if key not in seen:
                    seen.add(key)
                    yield key, obj, obj
            elif inspect.isclass(obj):
                key = f"{modname}.{name}"
                if key in seen:
                    continue
                seen.add(key)
                init = obj.__dict__.get("__init__")
                if init is not None:
                    yield key, init, obj
                for mname, member in obj.__dict__.items():
                    if mname.startswith("_") or not inspect.isfunction(member) or _overrides_foreign(obj, mname):
                        continue
                    yield f"{key}.{mname}", member, member


CALLABLES = list(_public_callables())


def test_the_walk_finds_the_package():
    keys = {key for key, _, _ in CALLABLES}
    assert "pin_env.core.ranking.rank_pinnings" in keys
    assert {"pin_env.agents.factory.make_agent", "pin_env.models.resolve_model"} <= keys
    assert len(keys) > 100


def test_parameter_parser_reads_numpydoc():
    doc = """Summary.

    Parameters
    ----------
    a, b : int
        Two numbers.
    *args : float
        More.

    Returns
    -------
    x : int
    """
    assert _documented_names(doc) == {"a", "b", "args"}
    assert _documented_names("Summary only.") is None


@pytest.mark.parametrize(("key", "func", "owner"), CALLABLES, ids=[key for key, _, _ in CALLABLES])
def test_public_callable_documents_its_parameters(key, func, owner):
    params = _parameters(func)
    if not params:
        return
    docs = [d for d in (inspect.getdoc(owner), func.__doc__) if d]
    assert docs, f"{key} has parameters {params} and no docstring"
    documented = set()
    for doc in docs:
        documented |= _documented_names(doc) or set()
    missing = [p for p in params if p not in documented]
    assert not missing, f"{key}: parameters {missing} are not in its numpydoc 'Parameters' section"
