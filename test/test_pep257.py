"""ament_pep257 with ament's convention (Sphinx or numpydoc docstrings, not Google's)."""

from ament_pep257.main import main
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=['exo_pneumatic', 'test', 'bench', 'launch'])
    assert rc == 0, 'Found code style errors / warnings'
