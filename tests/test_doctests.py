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


# Modules whose docstrings must hold examples (so an edit that drops them all fails here).
WITH_EXAMPLES = {"jaxsal", "jaxsal.kernel", "jaxsal.tracker", "jaxsal.opencv", "jaxsal.frames", "jaxsal.params",
                 "jaxsal.sweepfile", "jaxsal.svm", "jaxsal.svm.core", "jaxsal.svm.estimator", "jaxsal.svm.online",
                 "jaxsal.correlation", "jaxsal.sweep"}


def test_every_module_is_collected_once():
    assert len(MODULES) == len(set(MODULES)) and "jaxsal.kernel" in MODULES and "jaxsal.sweep.cv" in MODULES
    assert WITH_EXAMPLES <= {"jaxsal", *MODULES}


@pytest.mark.parametrize("name", ["jaxsal", *MODULES])
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0
    assert result.attempted > 0 or name not in WITH_EXAMPLES
