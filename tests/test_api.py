"""The public API: the top-level names are what planck_bayes's docstring
says they are (classes or functions, defined where ``_API`` says); every
module's ``__all__`` names exist and declare every public function and
class the module defines; every ``planck_bayes.x.y`` and
``planck_bayes/x.py`` the README and docs/ name exists."""

import importlib
import inspect
import pkgutil
import re
from importlib.metadata import version
from pathlib import Path

import pytest

import planck_bayes

ROOT = Path(__file__).resolve().parents[1]

# what the package docstring lists, by kind: the classes; the rest are functions
CLASSES = {"Config", "RingTable", "Observations", "Posterior", "ForwardExpansion", "RingNoise",
           "MarginalOffsets", "ChainFile", "ValidationOptions", "Grid"}


def _docstring_names():
    """The names of the package docstring's API list (its indented lines)."""
    lines = planck_bayes.__doc__.split("::", 1)[1].splitlines()
    names = []
    for line in lines:
        if line.startswith("    "):
            left = re.split(r"\s{2,}", line.strip())[0]
            names += [n.strip() for n in left.split(",")]
    return names


def _modules():
    """Every module of the package, imported (``__main__`` left out: it runs
    the command)."""
    found = pkgutil.walk_packages(planck_bayes.__path__, "planck_bayes.")
    return [importlib.import_module(m.name) for m in found if not m.name.endswith("__main__")]


def test_public_api():
    assert planck_bayes.__version__ == version("planck_bayes")
    api = [n for n in planck_bayes.__all__ if n != "__version__"]
    assert len(set(api)) == len(api)
    assert sorted(_docstring_names()) == sorted(api)  # the docstring lists exactly __all__
    for name in api:
        obj = getattr(planck_bayes, name)
        assert obj.__module__ == f"planck_bayes.{planck_bayes._API[name]}", name
        assert obj.__name__ == name
        if name in CLASSES:
            assert inspect.isclass(obj), name
        else:
            assert inspect.isfunction(obj), name
        assert inspect.getdoc(obj), name  # documented
    with pytest.raises(AttributeError, match="not_a_thing"):
        planck_bayes.not_a_thing


def test_every_module_declares_what_it_defines():
    """A module's ``__all__`` names exist, are public, and are every public
    function and class the module defines (a helper used elsewhere is
    declared; one used only at home has a leading underscore). Modules
    without ``__all__``: only the subpackages' ``__init__``, which define
    nothing."""
    modules = _modules()
    assert len(modules) > 50
    for mod in modules:
        defined = {n for n, v in vars(mod).items()
                   if not n.startswith("_") and (inspect.isfunction(v) or inspect.isclass(v))
                   and v.__module__ == mod.__name__}
        if not hasattr(mod, "__all__"):
            assert mod.__file__.endswith("__init__.py") and not defined, mod.__name__
            continue
        declared = list(mod.__all__)
        assert len(set(declared)) == len(declared), mod.__name__
        assert [n for n in declared if not hasattr(mod, n)] == [], mod.__name__
        assert [n for n in declared if n.startswith("_") and n != "__version__"] == [], mod.__name__
        assert sorted(defined - set(declared)) == [], mod.__name__


def _resolves(dotted):
    """Whether ``planck_bayes.a.b.c`` is a module or an attribute of one."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for p in parts[k:]:
                obj = getattr(obj, p)
        except AttributeError:
            return False
        return True
    return False


def test_docs_name_what_exists():
    """Every ``planck_bayes.x.y`` (module, class, function, constant, in an
    import or in the text) and every ``planck_bayes/x.py`` path in
    README.md and docs/*.md exists."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    assert len(files) > 10
    missing, seen = [], 0
    for f in files:
        text = f.read_text()
        for m in re.finditer(r"\bplanck_bayes(?:\.[A-Za-z_]\w*)+", text):
            seen += 1
            if not _resolves(m.group(0)):
                missing.append((f.name, m.group(0)))
        for m in re.finditer(r"from (planck_bayes[\w.]*) import ([\w, ]+)", text):
            for name in m.group(2).split(","):
                if not _resolves(f"{m.group(1)}.{name.strip()}"):
                    missing.append((f.name, f"{m.group(1)}.{name.strip()}"))
        for m in re.finditer(r"\bplanck_bayes/[\w/]+\.(?:py|ecsv)\b", text):
            seen += 1
            if not (ROOT / m.group(0)).is_file():
                missing.append((f.name, m.group(0)))
    assert seen > 50
    assert missing == []
