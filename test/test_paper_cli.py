"""Tests of the ``paper`` executable (exo_pneumatic.paper.cli), run in-process."""

import csv
import io
import json
import sys

from exo_pneumatic import cli
from exo_pneumatic.paper import cli as paper_cli
from exo_pneumatic.paper import figures
import pytest

C = (804e-6 + 725e-6) * 0.032


def run(capsys, *argv):
    rc = paper_cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_profiles_json_exact_shape(capsys):
    rc, out, err = run(capsys, 'profiles', '--format', 'json')
    assert rc == 0 and err == ''
    assert out.startswith(
        '{"profiles": {"A": [{"point": 1, "a": "open", "b": "closed", "pa_pa": 100000.0, '
        '"pb_pa": 100000.0, "torque_nm": 0.0, "stiffness_nm_per_rad": 2.505}, ')
    obj = json.loads(out)
    assert list(obj) == ['profiles']
    assert list(obj['profiles']) == ['A', 'B', 'C']
    for name, rows in obj['profiles'].items():
        assert [r['point'] for r in rows] == list(range(1, 11))
        for r in rows:
            assert list(r)[:7] == ['point', 'a', 'b', 'pa_pa', 'pb_pa', 'torque_nm',
                                   'stiffness_nm_per_rad']
            assert r['a'] in ('open', 'closed') and r['b'] in ('open', 'closed')
            floats = ('pa_pa', 'pb_pa', 'torque_nm', 'stiffness_nm_per_rad')
            assert all(isinstance(r[k], float) for k in floats)
        assert rows[9]['torque_nm'] == 11.3
    a = obj['profiles']['A']
    assert a[4] == {'point': 5, 'a': 'open', 'b': 'closed', 'pa_pa': 100000.0, 'pb_pa': 0.0,
                    'torque_nm': 4.8928, 'stiffness_nm_per_rad': 0.0}
    assert a[5]['pa_pa'] == pytest.approx(126190.3, abs=0.05)
    assert obj['profiles']['B'][5]['b'] == 'open'
    assert obj['profiles']['B'][5]['pb_pa'] == 100000.0
    assert obj['profiles']['C'][4]['stiffness_nm_per_rad'] == 7.515


def test_profiles_csv_parses(capsys):
    rc, out, _ = run(capsys, 'profiles', '--format', 'csv')
    assert rc == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 30
    assert rows[0] == {'profile': 'A', 'point': '1', 'a': 'open', 'b': 'closed',
                       'pa_pa': '100000.0', 'pb_pa': '100000.0', 'torque_nm': '0.0',
                       'stiffness_nm_per_rad': '2.505'}
    assert float(rows[14]['stiffness_nm_per_rad']) == 2.505  # B point 5


def test_profiles_table_and_generalised_geometry(capsys):
    rc, out, _ = run(capsys, 'profiles')
    assert rc == 0
    assert 'stiffness_nm_per_rad' in out and '126190.3' in out
    rc, out, _ = run(capsys, 'profiles', '--format', 'json', '--polytropic-n', '1.4')
    assert json.loads(out)['profiles']['A'][0]['stiffness_nm_per_rad'] == pytest.approx(
        1.4 * 2.5051136, abs=1e-3)
    rc, out, _ = run(capsys, '--polytropic-n', '1.4')
    assert rc == 0 and '3.507' in out


def test_deviation(capsys):
    rc, out, _ = run(capsys, 'deviation', '--format', 'csv', '--points', '5')
    assert rc == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert [float(r['x_m']) for r in rows] == [-0.014, -0.007, 0.0, 0.007, 0.014]
    assert {float(r['Q_A5_nm']) for r in rows} == {4.8928}
    x = 0.014
    expected = (200e3 * 0.0625 / (0.0625 - x) - 100e3 * 0.0625 / (0.0625 + x)) * C
    assert float(rows[-1]['Q_C5_nm']) == pytest.approx(expected, abs=1e-4)
    rc, out, _ = run(capsys, 'deviation', '--format', 'json')
    obj = json.loads(out)['deviation']
    assert len(obj['x_m']) == 29
    assert [(c['profile'], c['point']) for c in obj['curves']] == [
        (n, p) for n in 'ABC' for p in (1, 5, 9)]


def test_gravity_transparency_a_far_below_c(capsys):
    rc, out, _ = run(capsys, 'gravity', '--format', 'json')
    assert rc == 0
    obj = json.loads(out)['gravity']
    t = obj['transparency']
    assert t['A']['point'] == 5 and t['C']['point'] == 5
    assert t['A']['rms_nm'] < 0.2 < 1.5 < t['C']['rms_nm']
    assert t['A']['max_abs_nm'] == pytest.approx(0.3605, abs=1e-4)
    assert obj['torque_g_nm'][len(obj['q_rad']) // 2] == pytest.approx(-5.0, abs=1e-3)
    rc, out, _ = run(capsys, 'gravity')
    assert rc == 0 and 'Transparency' in out and 'rms_nm' in out


def test_solve_outputs(capsys):
    rc, out, _ = run(capsys, 'solve', '--torque', '5', '--stiffness', '0', '--format', 'json')
    assert rc == 0
    obj = json.loads(out)
    assert obj['config']['a'] == 'closed' and obj['config']['b'] == 'closed'
    assert obj['config']['pb_pa'] == 0.0
    assert obj['config']['pa_pa'] == pytest.approx(5.0 / C, abs=0.05)
    assert obj['config']['torque_nm'] == 5.0
    assert obj['config']['stiffness_nm_per_rad'] == pytest.approx(2.56, abs=1e-4)
    rc, out, _ = run(capsys, 'solve', '--torque', '4.8928')
    assert rc == 0 and 'open' in out and 'closed' in out
    rc, out, _ = run(capsys, 'solve', '--torque', '4.8928', '--floor-pa', '5000',
                     '--format', 'csv')
    row = next(csv.DictReader(io.StringIO(out)))
    assert (row['a'], row['b'], float(row['pb_pa'])) == ('closed', 'closed', 5000.0)


def test_envelope_output(capsys):
    rc, out, _ = run(capsys, 'envelope', '--format', 'csv', '--points', '7')
    assert rc == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 7
    assert float(rows[-1]['torque_nm']) == pytest.approx(29.3568)
    assert float(rows[3]['stiffness_min_nm_per_rad']) == 0.0
    assert float(rows[3]['stiffness_max_nm_per_rad']) == pytest.approx(30.0614)


@pytest.mark.parametrize('argv, match', [
    (['solve', '--torque', '40'], 'feasible torque range is [-29.3568, 29.3568] N m'),
    (['solve', '--torque', 'nan'], 'torque_nm must be finite'),
    (['solve', '--torque', '5', '--stiffness', '-1'], 'stiffness_nm_per_rad must be >= 0'),
    (['solve', '--torque', '5', '--ceil-pa', '50000'], 'p_ceil_pa must be >= p_atm'),
    (['solve', '--torque', 'five'], 'invalid float value'),
    (['solve'], 'required: --torque'),
    (['profiles', '--format', 'xml'], 'invalid choice'),
    (['profiles', '--polytropic-n', '3'], 'polytropic_n must be in'),
    (['gravity', '--mass-kg', '-2'], 'mass_kg must be >= 0'),
    (['deviation', '--points', '1'], 'n_points must be an integer >= 2'),
    (['nonsense'], 'invalid choice'),
])
def test_bad_input_exits_2_without_traceback(capsys, argv, match):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert match in err
    assert 'Traceback' not in err


def test_default_prints_profiles_transparency_and_summary(capsys):
    rc, out, _ = run(capsys)
    assert rc == 0
    assert 'Profiles A, B, C' in out and 'Transparency' in out
    summary = out.strip().splitlines()[-1]
    assert summary.startswith('summary:')
    assert 'A 0.000, B 2.505, C 7.515' in summary


def test_reached_through_the_prefixed_dispatcher(capsys, monkeypatch):
    monkeypatch.setattr(sys, 'argv', ['exo-pneumatic'])
    assert cli.main(['paper', 'profiles', '--format', 'json']) == 0
    assert json.loads(capsys.readouterr().out)['profiles']['A'][0]['point'] == 1


def test_figures_write_pngs(capsys, tmp_path):
    pytest.importorskip('matplotlib')
    out_dir = tmp_path / 'figs'
    rc, out, err = run(capsys, 'figures', '--out', str(out_dir))
    assert rc == 0, err
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == sorted(figures.FIGURE_FILES)
    assert len(names) == 8
    for name in names:
        data = (out_dir / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 5000
    assert out.split() == [str(out_dir / n) for n in figures.FIGURE_FILES]


def test_figures_without_matplotlib_exit_2(capsys, tmp_path, monkeypatch):
    for name in ('matplotlib', 'matplotlib.figure', 'matplotlib.backends',
                 'matplotlib.backends.backend_agg'):
        monkeypatch.setitem(sys.modules, name, None)
    rc, out, err = run(capsys, 'figures', '--out', str(tmp_path))
    assert rc == 2
    assert 'need matplotlib' in err and 'Traceback' not in err
