"""ament_pep257 with ament's convention (Sphinx or numpydoc docstrings, not Google's)."""

import pytest

main = pytest.importorskip('ament_pep257.main', reason='ament_pep257 is not installed').main


@pytest.mark.linter
@pytest.mark.pep257
@pytest.mark.slow
def test_pep257():
    rc = main(argv=['exo_pneumatic', 'test', 'bench', 'launch'])
    assert rc == 0, 'Found code style errors / warnings'
