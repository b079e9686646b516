"""The docstring examples of the main entry points run."""

import doctest

import pytest

import jaxsal
from jaxsal import color, histogram, saliency, svm, sweep, sweepfile, tracker


@pytest.mark.parametrize("module", [jaxsal, color, histogram, saliency, tracker, svm, sweep, sweepfile], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0
    if module is not svm:
        assert result.attempted > 0
