"""
The hardware the simulated plant imitates, as figures: valve timing, sensors, command path.

Four frozen dataclasses, each validated (finite, >= 0; a ``ValueError`` names the field):

- :class:`ValveTiming`: every valve of every line (supply, vacuum, atmosphere) waits its dead
  time after the driver switches it, then its opening fraction ramps linearly over its switch
  time (0 -> 1 opening, 1 -> 0 closing);
- :class:`PressureSensor`: each line's transducer, a first-order lag, white noise and an ADC
  step (``round(value / step) * step``; noise before the ADC);
- :class:`Encoder`: each joint's position sensor, quantised and noisy, and the velocity a
  driver makes of it (consecutive samples differenced at the plant step, then a first-order
  low-pass filter);
- :class:`CommandTransport`: the path from the drive to the valve drivers, a delay with
  uniform jitter that never reorders one joint's commands.

:class:`HardwareProfile` groups them; :data:`IDEAL` (every figure 0: today's ideal plant),
:data:`LAB` (the datasheet figures of docs/plant.md) and :data:`SLOW_LAB` (commands 30 ms
late with +-5 ms of jitter, twice the lab's noise).  :data:`PARAMETERS` names each figure as
the ``sim_plant`` parameter ``hardware.<name>`` (with its unit and range), and
:func:`load_profile` reads a profile from a ROS 2 parameter file (``config/hardware/*.yaml``).
The models that act on these figures are :mod:`exo_pneumatic.plant.actuation` and
:mod:`exo_pneumatic.plant.sensors`.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import math
import os
from typing import Any

from exo_pneumatic.model.checks import finite_fields
import yaml


@dataclasses.dataclass(frozen=True)
class _Figures:
    """A group of hardware figures: each finite and >= 0; all 0 is the ideal hardware."""

    def __post_init__(self) -> None:
        finite_fields(self, [f.name for f in dataclasses.fields(self)], minimum=0.0)

    @property
    def ideal(self) -> bool:
        """Return True when every figure is 0 (this part of the hardware is ideal)."""
        return all(getattr(self, f.name) == 0.0 for f in dataclasses.fields(self))


@dataclasses.dataclass(frozen=True)
class ValveTiming(_Figures):
    """
    Dead and switch times of every valve (supply, vacuum and atmosphere of every line).

    After the driver switches a valve it keeps its opening for the dead time, then its
    opening fraction ramps linearly to the new state over the switch time.  All zero: a valve
    acts in the integration step it is switched in.

    :param open_dead_time_s: from the driver switching on to the valve starting to open, s.
    :param open_switch_time_s: from starting to open to fully open, s.
    :param close_dead_time_s: from the driver switching off to the valve starting to close, s.
    :param close_switch_time_s: from starting to close to fully closed, s.
    """

    open_dead_time_s: float = 0.0
    open_switch_time_s: float = 0.0
    close_dead_time_s: float = 0.0
    close_switch_time_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class PressureSensor(_Figures):
    """
    The pressure transducer of every line.

    ``reading = round((lagged + noise) / resolution_pa) * resolution_pa``, where ``lagged``
    follows the true pressure through a first-order lag integrated at every plant step and the
    noise is white, drawn for every reading; a noisy reading is never below 0 (an absolute
    transducer's zero).

    :param noise_std_pa: standard deviation of the white noise of a reading, Pa.
    :param lag_s: time constant of the first-order lag, s (0: none).
    :param resolution_pa: ADC step, Pa (0: continuous).
    """

    noise_std_pa: float = 0.0
    lag_s: float = 0.0
    resolution_pa: float = 0.0


@dataclasses.dataclass(frozen=True)
class Encoder(_Figures):
    """
    The position sensor of every joint and the velocity its driver publishes.

    At every plant step the encoder samples ``round((q + noise) / resolution_rad) *
    resolution_rad``; the published velocity is the difference of consecutive samples over
    the step, through a first-order low-pass filter of ``velocity_filter_s``.  All zero: the
    true position and the true velocity.

    :param resolution_rad: quantisation step of the position, rad (0: continuous).
    :param noise_std_rad: standard deviation of the white noise of a sample, rad.
    :param velocity_filter_s: time constant of the driver's velocity filter, s (0: none).
    """

    resolution_rad: float = 0.0
    noise_std_rad: float = 0.0
    velocity_filter_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class CommandTransport(_Figures):
    """
    The path of a valve command from the plant's input to the valve drivers.

    A command given at ``t`` reaches the drivers at ``t + delay_s + u``, ``u`` uniform in
    ``[-jitter_s, +jitter_s]`` (seeded), never before a command of the same joint given
    earlier (a command that would overtake one is applied with it), at the first integration
    step boundary at or after that time.

    :param delay_s: mean delay, s.
    :param jitter_s: half-width of the uniform jitter, s (<= ``delay_s``: never early).
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.jitter_s > self.delay_s:
            raise ValueError('jitter_s must be <= delay_s (a command never arrives before it '
                             'is sent), got jitter_s {!r} > delay_s {!r}'.format(
                                 self.jitter_s, self.delay_s))


@dataclasses.dataclass(frozen=True)
class HardwareProfile:
    """
    The four hardware models of the plant.

    :param valves: the valves' :class:`ValveTiming`.
    :param pressure: the lines' :class:`PressureSensor`.
    :param encoder: the joints' :class:`Encoder`.
    :param command: the :class:`CommandTransport` to the valve drivers.
    """

    valves: ValveTiming = ValveTiming()
    pressure: PressureSensor = PressureSensor()
    encoder: Encoder = Encoder()
    command: CommandTransport = CommandTransport()

    def __post_init__(self) -> None:
        for name, kind in (('valves', ValveTiming), ('pressure', PressureSensor),
                           ('encoder', Encoder), ('command', CommandTransport)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError('{} must be a {}, got {!r}'.format(
                    name, kind.__name__, getattr(self, name)))

    @property
    def ideal(self) -> bool:
        """Return True when every part is ideal: the plant as without a hardware model."""
        return (self.valves.ideal and self.pressure.ideal and self.encoder.ideal
                and self.command.ideal)

    def replace(self, **figures: float) -> HardwareProfile:
        """
        Return a copy with some figures changed, by parameter name (:data:`PARAMETERS`).

        :param figures: e.g. ``command_delay_s=0.03``.
        :raises ValueError: for an unknown name or an invalid figure.
        """
        parts: dict[str, dict[str, float]] = {}
        for name, value in figures.items():
            if name not in PARAMETERS:
                raise ValueError('unknown hardware figure {!r}; known: {}'.format(
                    name, ', '.join(PARAMETERS)))
            part, field = PARAMETERS[name][:2]
            parts.setdefault(part, {})[field] = value
        return dataclasses.replace(self, **{
            part: dataclasses.replace(getattr(self, part), **fields)
            for part, fields in parts.items()})

    def parameters(self) -> dict[str, float]:
        """Return ``{name: value}`` of every figure, by parameter name (:data:`PARAMETERS`)."""
        return {name: float(getattr(getattr(self, part), field))
                for name, (part, field, _, _, _) in PARAMETERS.items()}


PARAMETERS: dict[str, tuple[str, str, str, float, float]] = {
    'valve_open_dead_time_s': (
        'valves', 'open_dead_time_s',
        'valve dead time from the driver switching on to the valve starting to open, s',
        0.0, 0.1),
    'valve_open_switch_time_s': (
        'valves', 'open_switch_time_s',
        'valve switch time from starting to open to fully open (linear ramp), s', 0.0, 0.1),
    'valve_close_dead_time_s': (
        'valves', 'close_dead_time_s',
        'valve dead time from the driver switching off to the valve starting to close, s',
        0.0, 0.1),
    'valve_close_switch_time_s': (
        'valves', 'close_switch_time_s',
        'valve switch time from starting to close to fully closed (linear ramp), s', 0.0, 0.1),
    'pressure_noise_std_pa': (
        'pressure', 'noise_std_pa',
        'pressure sensor: standard deviation of the white noise of a reading, Pa', 0.0, 1e5),
    'pressure_lag_s': (
        'pressure', 'lag_s', 'pressure sensor: time constant of its first-order lag, s',
        0.0, 1.0),
    'pressure_resolution_pa': (
        'pressure', 'resolution_pa', 'pressure sensor: ADC step, Pa (0: continuous)', 0.0, 1e5),
    'encoder_resolution_rad': (
        'encoder', 'resolution_rad', 'encoder: quantisation step of the position, rad '
        '(0: continuous)', 0.0, 0.1),
    'encoder_noise_std_rad': (
        'encoder', 'noise_std_rad',
        'encoder: standard deviation of the white noise of a sample, rad', 0.0, 0.1),
    'velocity_filter_s': (
        'encoder', 'velocity_filter_s', 'encoder driver: time constant of the first-order '
        'filter of the differenced positions published as velocity, s (0: none)', 0.0, 1.0),
    'command_delay_s': (
        'command', 'delay_s', 'valve command transport: mean delay to the valve drivers, s',
        0.0, 1.0),
    'command_jitter_s': (
        'command', 'jitter_s', 'valve command transport: half-width of the uniform jitter, '
        's (<= command_delay_s)', 0.0, 1.0),
}
"""
``name: (part, field, description with unit, low, high)`` of every figure; ``sim_plant``
declares each as the read-only parameter ``hardware.<name>`` with that range.
"""

IDEAL = HardwareProfile()
"""Every figure 0: valves act at once, exact sensors, commands act in the step they are given."""

LAB = HardwareProfile(
    # Festo MH1 miniature solenoid valves: response time about 4 ms (brochure); split into
    # a dead time and a linear stroke (docs/plant.md gives the source and the assumptions).
    valves=ValveTiming(open_dead_time_s=0.003, open_switch_time_s=0.001,
                       close_dead_time_s=0.003, close_switch_time_s=0.001),
    # Honeywell TruStability HSC, 0-10 bar absolute, 14-bit digital, transfer function A
    # (10-90 % of 2^14 counts): 1 MPa / 13108 counts; output updated at about 2 kHz.
    pressure=PressureSensor(noise_std_pa=100.0, lag_s=0.001,
                            resolution_pa=1e6 / (14746 - 1638)),
    # ams AS5048A, 14-bit magnetic encoder: 2 pi / 2^14 rad per count, output noise
    # 0.06 deg rms; the driver's velocity filter is ours.
    encoder=Encoder(resolution_rad=2.0 * math.pi / 2 ** 14,
                    noise_std_rad=math.radians(0.06), velocity_filter_s=0.02),
    # drive PC to the valve board over a USB / EtherCAT I/O link (an assumption).
    command=CommandTransport(delay_s=0.003, jitter_s=0.001))
"""The lab's hardware, from the datasheets of docs/plant.md (the ``sim_plant`` defaults)."""

SLOW_LAB = LAB.replace(
    command_delay_s=0.030, command_jitter_s=0.005,
    pressure_noise_std_pa=2.0 * LAB.pressure.noise_std_pa,
    encoder_noise_std_rad=2.0 * LAB.encoder.noise_std_rad)
"""The lab with commands 30 ms late (+-5 ms of jitter) and twice its sensor noise."""

PROFILES: dict[str, HardwareProfile] = {'ideal': IDEAL, 'lab': LAB, 'slow_lab': SLOW_LAB}
"""The named profiles, as ``config/hardware/<name>.yaml`` names them."""

NODE = 'sim_plant'
"""The node whose parameters a profile file sets."""
ALL_NODES = '/**'
"""The section of every node, where the package's profile files set the figures."""
PREFIX = 'hardware'
"""The namespace of the figures among the node's parameters."""


def profile_from_parameters(values: Mapping[str, Any],
                            base: HardwareProfile = LAB) -> HardwareProfile:
    """
    Return the profile of ``hardware.*`` parameter values; figures not given keep ``base``'s.

    :param values: ``{name: value}`` by :data:`PARAMETERS` name (without ``hardware.``).
    :param base: the profile of the figures not given (the node's defaults are :data:`LAB`).
    :raises ValueError: for an unknown name or an invalid figure.
    """
    unknown = sorted(set(values) - set(PARAMETERS))
    if unknown:
        raise ValueError('unknown hardware parameters {}; known: {}'.format(
            ', '.join(unknown), ', '.join(PARAMETERS)))
    return base.replace(**dict(values))


def file_parameters(path: str | os.PathLike[str]) -> dict[str, Any]:
    """
    Return the ``hardware.*`` values a ROS 2 parameter file sets for ``sim_plant``.

    The package's profiles set them for every node (``/**:``), so that a user's later
    ``-p hardware.<figure>:=value`` wins over them; a lab's own file may as well name the node
    (``sim_plant:``, taken after ``/**``, as rcl does). Either section's ``ros__parameters`` may
    nest them (``hardware: {command_delay_s: 0.03}``) or write them dotted
    (``hardware.command_delay_s``).

    :param path: the YAML file.
    :returns: ``{name: value}`` without the ``hardware.`` prefix.
    :raises ValueError: for a file that is not such a parameter file.
    """
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream)
    if not isinstance(document, dict):
        raise ValueError('{}: not a ROS 2 parameter file'.format(path))
    sections = [key for key in (ALL_NODES, NODE, '/' + NODE, '/**/' + NODE) if key in document]
    if not sections:
        raise ValueError('{}: no {}: or {}: ros__parameters: section'.format(
            path, ALL_NODES, NODE))
    values: dict[str, Any] = {}
    for key in sections:
        section = document[key].get('ros__parameters') \
            if isinstance(document[key], dict) else None
        if not isinstance(section, dict):
            raise ValueError('{}: {}: ros__parameters must be a mapping'.format(path, key))
        for name, value in section.items():
            if name == PREFIX and isinstance(value, dict):
                values.update(value)
            elif isinstance(name, str) and name.startswith(PREFIX + '.'):
                values[name[len(PREFIX) + 1:]] = value
    return values


def load_profile(path: str | os.PathLike[str], base: HardwareProfile = LAB) -> HardwareProfile:
    """
    Return the :class:`HardwareProfile` a ROS 2 parameter file sets (``config/hardware/``).

    :param path: the YAML file (a ``/**:`` or ``sim_plant:`` section, see
        :func:`file_parameters`).
    :param base: the profile of the figures the file does not set (the node's defaults).
    :raises ValueError: for an unknown figure, an invalid value or a malformed file.
    """
    return profile_from_parameters(file_parameters(path), base)


__all__ = [
    'ALL_NODES', 'CommandTransport', 'Encoder', 'file_parameters', 'HardwareProfile', 'IDEAL',
    'LAB', 'load_profile', 'NODE', 'PARAMETERS', 'PREFIX', 'PressureSensor', 'PROFILES',
    'profile_from_parameters', 'SLOW_LAB', 'ValveTiming',
]
