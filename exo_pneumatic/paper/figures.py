"""
The data of the paper's Figures 3-9 and of the drive envelope, and their plots.

The data functions are pure numpy; :func:`write_figures` imports matplotlib lazily (Agg
canvas, no pyplot state) and raises ``ImportError`` when it is missing.
"""

from collections.abc import Sequence
import os
from typing import TYPE_CHECKING
from typing import TypedDict

from exo_pneumatic.model import gravity as gravity_mod
from exo_pneumatic.model import profiles as profiles_mod
from exo_pneumatic.model import solver
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.profiles import ProfilePoint
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # matplotlib is imported only when a figure is drawn
    from matplotlib.axes import Axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

DEVIATION_X_MAX_M = 0.014
"""Half-range of the piston deviation of Figure 7, m (``q`` about 0.436 rad)."""

DEVIATION_POINTS = (1, 5, 9)
"""The profile points of Figure 7 (torques 0, 4.89 and 10.02 N m)."""

GRAVITY_CASES = (('A', 5), ('C', 5))
"""The (profile, point) pairs of Figures 8 and 9."""

FIGURE_FILES = (
    'fig3_profile_a.png', 'fig4_profile_b.png', 'fig5_profile_c.png',
    'fig6_torque_stiffness.png', 'fig7_deviation.png', 'fig8_gravity_profile_a.png',
    'fig9_gravity_profile_c.png', 'envelope.png',
)
"""The files :func:`write_figures` writes, in order."""


class DeviationCurve(TypedDict):
    """``Q_p(x)`` from one profile point (:func:`deviation_data`)."""

    profile: str
    point: int
    torque_nm: npt.NDArray[np.float64]


class DeviationData(TypedDict):
    """Figure 7's data (:func:`deviation_data`)."""

    x_m: npt.NDArray[np.float64]
    q_rad: npt.NDArray[np.float64]
    curves: list[DeviationCurve]


class GravityCase(TypedDict):
    """One (profile, point) case of Figures 8 and 9 (:func:`gravity_data`)."""

    profile: str
    point: int
    config: ProfilePoint
    torque_p_nm: npt.NDArray[np.float64]
    torque_h_nm: npt.NDArray[np.float64]
    transparency: dict[str, float]


class GravityData(TypedDict):
    """Figures 8 and 9's data (:func:`gravity_data`)."""

    q_rad: npt.NDArray[np.float64]
    torque_g_nm: npt.NDArray[np.float64]
    cases: list[GravityCase]


def _point(name: str, number: int, geometry: DriveGeometry) -> ProfilePoint:
    return profiles_mod.profile(name, geometry)[number - 1]


def deviation_data(geometry: DriveGeometry = PAPER_GEOMETRY,
                   points: Sequence[int] = DEVIATION_POINTS,
                   x_max_m: float = DEVIATION_X_MAX_M, n_points: int = 29) -> DeviationData:
    """
    Return ``Q_p(x)`` from the given points of every profile (Figure 7).

    :param geometry: the drive geometry.
    :param points: profile point numbers (1..10).
    :param x_max_m: half-range of the piston deviation, m.
    :param n_points: number of deviations over ``[-x_max_m, x_max_m]`` (>= 2).
    :returns: dict with ``x_m``, ``q_rad`` (arrays) and ``curves``: list of dicts
        ``{'profile', 'point', 'torque_nm' (array)}``.
    :raises ValueError: on invalid inputs.
    """
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 2:
        raise ValueError('n_points must be an integer >= 2, got {!r}'.format(n_points))
    x = np.linspace(-x_max_m, x_max_m, n_points)
    curves: list[DeviationCurve] = []
    for name in profiles_mod.PROFILE_NAMES:
        table = profiles_mod.profile(name, geometry)
        for number in points:
            if not 1 <= number <= len(table):
                raise ValueError('points must be in 1..10, got {!r}'.format(number))
            curves.append({'profile': name, 'point': number,
                           'torque_nm': np.asarray(table[number - 1].torque_at_nm(x, geometry))})
    return {'x_m': x, 'q_rad': x / geometry.reel_radius_m, 'curves': curves}


def gravity_data(geometry: DriveGeometry = PAPER_GEOMETRY,
                 gravity: GravityModel = gravity_mod.DEFAULT_GRAVITY,
                 cases: Sequence[tuple[str, int]] = GRAVITY_CASES,
                 q_max_rad: float = gravity_mod.TRANSPARENCY_Q_MAX_RAD, n_points: int = 21,
                 theta_set_rad: float = 0.0) -> GravityData:
    """
    Return ``Q_g``, ``Q_p`` and ``Q_h = Q_g + Q_p`` over q for the cases (Figures 8, 9).

    :param geometry: the drive geometry.
    :param gravity: the segment's gravity model.
    :param cases: (profile, point) pairs.
    :param q_max_rad: half-range of the deviation, rad.
    :param n_points: number of deviations over ``[-q_max_rad, q_max_rad]`` (>= 2).
    :param theta_set_rad: joint angle of the set position, rad.
    :returns: dict with ``q_rad``, ``torque_g_nm`` (arrays) and ``cases``: list of dicts
        ``{'profile', 'point', 'config' (ProfilePoint), 'torque_p_nm', 'torque_h_nm',
        'transparency' (see :func:`exo_pneumatic.model.gravity.transparency`)}``.
    :raises ValueError: on invalid inputs.
    """
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 2:
        raise ValueError('n_points must be an integer >= 2, got {!r}'.format(n_points))
    q = np.linspace(-q_max_rad, q_max_rad, n_points)
    torque_g_nm = np.asarray(gravity.torque_nm(theta_set_rad + q))
    out: GravityData = {'q_rad': q, 'torque_g_nm': torque_g_nm, 'cases': []}
    for name, number in cases:
        pt = _point(name, number, geometry)
        args = (pt.pa_pa, pt.pb_pa, theta_set_rad, geometry, pt.a_open, pt.b_open)
        out['cases'].append({
            'profile': name, 'point': number, 'config': pt,
            'torque_p_nm': np.asarray(pt.torque_at_nm(q * geometry.reel_radius_m, geometry)),
            'torque_h_nm': np.asarray(gravity_mod.interaction_torque_nm(q, gravity, *args)),
            'transparency': gravity_mod.transparency(gravity, *args, q_max_rad=q_max_rad),
        })
    return out


def _figure(matplotlib_parts: 'tuple[type[Figure], type[FigureCanvasAgg]]',
            nrows: int = 1) -> 'tuple[Figure, list[Axes]]':
    figure_cls, canvas_cls = matplotlib_parts
    fig = figure_cls(figsize=(6.4, 4.2 if nrows == 1 else 6.4))
    canvas_cls(fig)
    axes = [fig.add_subplot(nrows, 1, i + 1) for i in range(nrows)]
    return fig, axes


def _save(fig: 'Figure', out_dir: str, name: str) -> str:
    path = os.path.join(out_dir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def write_figures(out_dir: str, geometry: DriveGeometry = PAPER_GEOMETRY,
                  gravity: GravityModel = gravity_mod.DEFAULT_GRAVITY,
                  p_floor_pa: float = solver.DEFAULT_FLOOR_PA,
                  p_ceil_pa: float = solver.DEFAULT_CEIL_PA) -> list[str]:
    """
    Write PNG plots of Figures 3-9 and of the envelope into ``out_dir`` (created if needed).

    :param out_dir: output directory.
    :param geometry: the drive geometry.
    :param gravity: the segment's gravity model (Figures 8, 9).
    :param p_floor_pa: vacuum floor of the envelope, Pa absolute.
    :param p_ceil_pa: supply ceiling of the envelope, Pa absolute.
    :returns: list of the written paths, in the order of :data:`FIGURE_FILES`.
    :raises ImportError: when matplotlib is not installed.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    parts = (Figure, FigureCanvasAgg)
    os.makedirs(out_dir, exist_ok=True)
    tables = profiles_mod.all_profiles(geometry)
    numbers = np.arange(1, 11)
    paths: list[str] = []

    for (name, table), fname, fig_no in zip(tables.items(), FIGURE_FILES[:3], (3, 4, 5)):
        fig, (ax,) = _figure(parts)
        ax.plot(numbers, [p.pa_pa / 1e3 for p in table], 'o-', label='p_a')
        ax.plot(numbers, [p.pb_pa / 1e3 for p in table], 's-', label='p_b')
        for p in table:
            if p.a_open:
                ax.annotate('open', (p.point, p.pa_pa / 1e3), textcoords='offset points',
                            xytext=(0, 6), ha='center', fontsize=7)
            if p.b_open:
                ax.annotate('open', (p.point, p.pb_pa / 1e3), textcoords='offset points',
                            xytext=(0, -12), ha='center', fontsize=7)
        ax.axvline(5.5, color='0.7', lw=0.8, ls='--')
        ax.set_xticks(numbers)
        ax.set_xlabel('point')
        ax.set_ylabel('pressure, kPa (absolute)')
        ax.set_title('Figure {}: profile {}'.format(fig_no, name))
        ax.legend()
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out_dir, fname))

    fig, (ax_q, ax_k) = _figure(parts, nrows=2)
    for name, table in tables.items():
        ax_q.plot(numbers, [p.torque_nm for p in table], 'o-', label=name)
        ax_k.plot(numbers, [p.stiffness_nm_per_rad for p in table], 'o-', label=name)
    ax_q.set_ylabel('torque Q_p, N m')
    ax_k.set_ylabel('stiffness K, N m/rad')
    ax_k.set_xlabel('point')
    ax_q.set_title('Figure 6: joint torque (the same for A, B, C) and stiffness')
    for ax in (ax_q, ax_k):
        ax.set_xticks(numbers)
        ax.legend()
        ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir, FIGURE_FILES[3]))

    dev = deviation_data(geometry, n_points=57)
    fig, (ax,) = _figure(parts)
    styles = {'A': '-', 'B': '--', 'C': ':'}
    for curve in dev['curves']:
        ax.plot(dev['x_m'], curve['torque_nm'], styles[curve['profile']],
                label='{} point {}'.format(curve['profile'], curve['point']))
    ax.set_xlabel('piston deviation x, m')
    ax.set_ylabel('torque Q_p, N m')
    ax.set_title('Figure 7: Q_p(x) from points 1, 5, 9')
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir, FIGURE_FILES[4]))

    grav = gravity_data(geometry, gravity, n_points=89)
    for case, fname, fig_no in zip(grav['cases'], FIGURE_FILES[5:7], (8, 9)):
        fig, (ax,) = _figure(parts)
        ax.plot(grav['q_rad'], grav['torque_g_nm'], label='Q_g')
        ax.plot(grav['q_rad'], case['torque_p_nm'], label='Q_p')
        ax.plot(grav['q_rad'], case['torque_h_nm'], lw=2, label='Q_h = Q_g + Q_p')
        ax.axhline(0.0, color='0.5', lw=0.8)
        ax.set_xlabel('deviation q, rad')
        ax.set_ylabel('torque, N m')
        ax.set_title('Figure {}: gravity compensation, profile {} point {} '
                     '(RMS |Q_h| {:.3f} N m)'.format(fig_no, case['profile'], case['point'],
                                                     case['transparency']['rms_nm']),
                     fontsize=9)
        ax.legend()
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out_dir, fname))

    env = solver.envelope(geometry, p_floor_pa, p_ceil_pa, n_points=241)
    fig, (ax,) = _figure(parts)
    ax.fill_between(env['torque_nm'], env['stiffness_min_nm_per_rad'],
                    env['stiffness_max_nm_per_rad'], alpha=0.25, label='achievable')
    ax.plot(env['torque_nm'], env['stiffness_min_nm_per_rad'], lw=1, label='K min')
    ax.plot(env['torque_nm'], env['stiffness_max_nm_per_rad'], lw=1, label='K max')
    for name, table in tables.items():
        ax.plot([p.torque_nm for p in table], [p.stiffness_nm_per_rad for p in table], 'o',
                ms=3, label='profile ' + name)
    ax.set_xlabel('torque Q_p, N m')
    ax.set_ylabel('stiffness K, N m/rad')
    ax.set_title('Drive envelope at x = 0 (floor {:g} kPa, ceiling {:g} kPa)'.format(
        p_floor_pa / 1e3, p_ceil_pa / 1e3), fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir, FIGURE_FILES[7]))
    return paths
