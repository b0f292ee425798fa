"""
Part d: the model without ROS: chamber functions, the solver, the plant and the closed loop.

Run as a child of ``bench/run.py``: ``python bench/model_bench.py --scale 1.0``.  Each
call figure is the best of three loops of at least ``0.25 s x scale`` of wall time each; the
real-time factors are the best of three runs of ``4 s x scale`` of simulated time.  An
*evaluation* is one torque plus one stiffness (``chamber.torque_nm`` and
``chamber.stiffness_nm_per_rad`` of one element); the real-time factor is simulated time per
wall time.
"""

from collections.abc import Callable
from collections.abc import Sequence
import math
import os
import sys
import time

import common


def _time_per_call(func: Callable[[], object], min_s: float, repeats: int = 3) -> float:
    """
    Return wall seconds per call of ``func()``: the best of ``repeats`` timed loops.

    Each loop runs at least ``min_s`` (repetitions doubled until then); the best loop is the
    least disturbed by other processes on the machine.
    """
    reps = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(reps):
            func()
        elapsed = time.perf_counter() - t0
        if elapsed >= min_s:
            break
        reps *= 2
    best = elapsed
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(reps):
            func()
        best = min(best, time.perf_counter() - t0)
    return best / reps


def chamber_figures(min_s: float) -> dict[str, float]:
    """Return evaluations per second for arrays of 12 and 10^6, and µs per scalar call."""
    from exo_pneumatic.model import chamber
    import numpy as np
    out: dict[str, float] = {}
    rng = np.random.default_rng(0)
    for n, label in ((12, '12'), (1000000, '1e6')):
        pa0 = rng.uniform(0.0, 600e3, n)
        pb0 = rng.uniform(0.0, 600e3, n)
        x = rng.uniform(-0.014, 0.014, n)

        def evaluate() -> None:
            chamber.torque_nm(pa0, pb0, x)
            chamber.stiffness_nm_per_rad(pa0, pb0, x)
        out['chamber_evals_per_s_' + label] = n / _time_per_call(evaluate, min_s)

    def scalar() -> None:
        chamber.torque_nm(200e3, 100e3, 0.004)
        chamber.stiffness_nm_per_rad(200e3, 100e3, 0.004)
    out['chamber_scalar_us_per_eval'] = 1e6 * _time_per_call(scalar, min_s)
    out['chamber_torque_scalar_us'] = 1e6 * _time_per_call(
        lambda: chamber.torque_nm(200e3, 100e3, 0.004), min_s)
    out['chamber_stiffness_scalar_us'] = 1e6 * _time_per_call(
        lambda: chamber.stiffness_nm_per_rad(200e3, 100e3, 0.004), min_s)
    return out


def solver_figures(min_s: float) -> dict[str, float]:
    """Return µs per ``solver.solve`` call (a mix of torques and stiffness requests)."""
    from exo_pneumatic.model import solver
    requests = [(q, k) for q in (-12.0, -3.0, 0.0, 4.8928, 5.0, 11.3, 20.0)
                for k in (0.0, 3.0, 15.0)]

    def solve_all() -> None:
        for torque, stiffness in requests:
            solver.solve(torque, stiffness, p_floor_pa=5e3)
    return {'solver_us_per_call': 1e6 * _time_per_call(solve_all, min_s) / len(requests)}


def plant_figures(sim_s: float) -> dict[str, float]:
    """Return the real-time factor of the 12-joint plant at 1 kHz, lines closed and open."""
    from exo_pneumatic.plant import JointPlantParams
    from exo_pneumatic.plant import PneumaticPlant
    out: dict[str, float] = {}
    for case in ('closed', 'open'):
        wall = math.inf
        for _ in range(3):
            plant = PneumaticPlant([JointPlantParams('j%d' % i) for i in range(12)])
            if case == 'open':
                for i in range(12):
                    plant.set_valves(i, 1 + i % 3, 1 + (i + 1) % 3)
            t0 = time.perf_counter()
            steps = plant.advance(sim_s)
            wall = min(wall, time.perf_counter() - t0)
        out['plant_rtf_' + case] = sim_s / wall
        out['plant_us_per_step_' + case] = 1e6 * wall / steps
    return out


def loop_figures(sim_s: float) -> dict[str, float]:
    """Return the real-time factor of :class:`ClosedLoop` (12 drives + plant, 200 Hz)."""
    from exo_pneumatic.model.joints import JOINT_NAMES
    from exo_pneumatic.sim.loop import ClosedLoop
    loop = ClosedLoop(JOINT_NAMES, rate_hz=200.0, startup_brake_s=0.5)
    loop.run(1.0)  # past the brake: the drives build their pressures
    wall = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        loop.run(sim_s)
        wall = min(wall, time.perf_counter() - t0)
    cycles = round(sim_s * 200.0)
    return {'loop_rtf': sim_s / wall, 'loop_us_per_cycle': 1e6 * wall / cycles}


def drive_step_figure(min_s: float) -> dict[str, float]:
    """Return µs per ``DriveController.step`` (a settled patient_in_charge drive)."""
    from exo_pneumatic.control.drive_control import DriveController
    from exo_pneumatic.model.joints import default_spec
    controller = DriveController(default_spec('right_j5'))
    state = {'t': 0.0}
    controller.step(0.0, 0.0, 0.0, 100e3, 100e3)

    def step() -> None:
        state['t'] += 0.005
        controller.step(state['t'], 0.001, 0.0, 100e3, 60e3)
    return {'drive_step_us': 1e6 * _time_per_call(step, min_s)}


def run_case(scale: float) -> common.Result:
    """Return every figure of part d as a flat dict."""
    min_s = 0.25 * scale
    out: common.Result = {}
    out.update(chamber_figures(min_s))
    out.update(solver_figures(min_s))
    out.update(drive_step_figure(min_s))
    out.update(plant_figures(max(0.5, 4.0 * scale)))
    out.update(loop_figures(max(0.5, 4.0 * scale)))
    out['loadavg_1min'] = os.getloadavg()[0]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, run, print the JSON result line."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--scale', type=float, default=1.0, help='time scale (quick: 0.1)')
    return common.child_main(parser, argv, lambda args: run_case(args.scale))


if __name__ == '__main__':
    sys.exit(main())
