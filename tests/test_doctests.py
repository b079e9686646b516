"""The docstring examples of every public module run, each module once."""

import doctest
import importlib
import pkgutil

import pytest

import jaxsal

# Modules whose examples need what the tests may not have (benchmark data) are
# marked ``# doctest: +SKIP`` inside; every module is collected here.
MODULES = sorted(
    m.name for m in pkgutil.walk_packages(jaxsal.__path__, prefix="jaxsal.")
    if not any(part.startswith("_") for part in m.name.split("."))
)


def test_every_module_is_collected_once():
    assert len(MODULES) == len(set(MODULES)) and "jaxsal.kernel" in MODULES and "jaxsal.sweep.cv" in MODULES


@pytest.mark.parametrize("name", ["jaxsal", *MODULES])
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0
