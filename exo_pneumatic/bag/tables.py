"""
Tidy tables of a bag: one table per joint, one row per control cycle, CSV or Parquet.

No rclpy at import (messages are decoded by :mod:`exo_pneumatic.bag.reader`).  A row is a
``/joint_states`` message (the control rate: the plant's or the hardware driver's cycle); its
columns, for one joint (:data:`COLUMNS`):

* ``time_s``: the ``/joint_states`` header stamp (simulated time in the simulation, from 0;
  the driver's clock on hardware), s;
* ``phase``: the session phase at ``time_s`` (from the bag's ``session_phases``; empty for a
  bag not made by a session), ``mode`` (``/exo/mode``) and ``drive_state``;
* ``position_rad``, ``velocity_rad_s`` and ``plant_effort_nm`` (``/joint_states``: the torque
  the plant or driver measures), ``set_position_rad``;
* ``pressure_a_pa``, ``pressure_b_pa`` (absolute) and their targets ``pressure_a_target_pa``,
  ``pressure_b_target_pa`` (NaN: the line is open), the valve codes ``valve_a``, ``valve_b``
  (0 closed, 1 supply, 2 vacuum, 3 atmosphere);
* ``effort_nm`` (Q_p, eq. 2, from the measured pressures) and ``stiffness_nm_per_rad`` (K,
  eq. 14), as the drive publishes them, and ``interaction_nm`` (the patient's torque Q_h).

Stamped messages (pressures, interaction torque) go to the row of their stamp; the drive's
outputs, which carry no stamp, to the row of the last ``/joint_states`` received before them
(the bag is read in the order it was written, the recorder's order of reception: the cycle
the drive answered, as the session's own data does); what is published on
change or every few cycles (mode, drive state, set position, targets, valves) holds until
the next message.  Missing values are empty in CSV and null in Parquet.
"""

import bisect
import csv
import json
import math
import os
from typing import Any
from typing import Callable
from typing import Mapping
from typing import Optional
from typing import Sequence

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.reader import bag_summary
from exo_pneumatic.bag.reader import BagError
from exo_pneumatic.bag.reader import iter_messages
from exo_pneumatic.bag.reader import require_clock

COLUMNS = ('time_s', 'phase', 'mode', 'drive_state', 'position_rad', 'velocity_rad_s',
           'plant_effort_nm', 'set_position_rad', 'pressure_a_pa', 'pressure_b_pa',
           'pressure_a_target_pa', 'pressure_b_target_pa', 'valve_a', 'valve_b', 'effort_nm',
           'stiffness_nm_per_rad', 'interaction_nm')
TEXT_COLUMNS = ('phase', 'mode', 'drive_state')
INTEGER_COLUMNS = ('valve_a', 'valve_b')
HELD_COLUMNS = ('mode', 'drive_state', 'set_position_rad', 'pressure_a_target_pa',
                'pressure_b_target_pa', 'valve_a', 'valve_b')
"""Published on change or every few cycles: a value holds until the next message."""
FORMATS = ('csv', 'parquet')
JOINT_STATES = '/joint_states'
MODE = '/exo/mode'
INTERACTION = '/exo/interaction_torque'
JOINT_LEAVES = ('pressure_a', 'pressure_b', 'pressure_targets', 'valves', 'effort', 'stiffness',
                'set_position', 'drive_state')


FLOAT64 = 'std_msgs/msg/Float64'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
RAW_TYPES = (FLOAT64, FLUID_PRESSURE)


class _Float64:
    __slots__ = ('data',)

    def __init__(self, data: float) -> None:
        self.data = data


class _FluidPressure:
    __slots__ = ('stamp_ns', 'fluid_pressure')

    def __init__(self, stamp_ns: int, fluid_pressure: float) -> None:
        self.stamp_ns = stamp_ns
        self.fluid_pressure = fluid_pressure


def _stamp_ns(msg: Any) -> int:
    if isinstance(msg, _FluidPressure):
        return msg.stamp_ns
    return int(msg.header.stamp.sec) * 1000000000 + int(msg.header.stamp.nanosec)


def bag_joints(summary: Mapping[str, Any]) -> list[str]:
    """Return the joints with a topic under ``/exo/<joint>/`` in the bag, sorted."""
    joints = set()
    for name in summary['topics']:
        parts = name.split('/')
        if len(parts) == 4 and parts[1] == 'exo' and parts[3] in JOINT_LEAVES:
            joints.add(parts[2])
    return sorted(joints)


def _phase_finder(custom_data: Mapping[str, str]) -> Callable[[float], str]:
    """Return ``time_s -> phase name`` from the bag's ``session_phases`` ('' without)."""
    text = custom_data.get(bag_metadata.PHASES_KEY)
    try:
        phases = json.loads(text) if text else []
        ends = [float(p['end_s']) for p in phases]
        names = [str(p['name']) for p in phases]
        starts = [float(p['start_s']) for p in phases]
    except (ValueError, TypeError, KeyError):
        return lambda time_s: ''

    def find(time_s: float) -> str:
        index = bisect.bisect_right(ends, time_s + 1e-9)
        if index < len(names) and starts[index] <= time_s + 1e-9:
            return names[index]
        if names and index == len(names) and abs(time_s - ends[-1]) < 1e-6:
            return names[-1]
        return ''
    return find


class _Table:
    """The rows of one joint being built."""

    def __init__(self) -> None:
        self.columns: dict[str, list[Any]] = {name: [] for name in COLUMNS}
        self.held: dict[str, Any] = dict.fromkeys(HELD_COLUMNS)
        self.rows_by_stamp: dict[int, int] = {}
        self.pending: dict[int, list[tuple[str, float]]] = {}

    @property
    def last_row(self) -> Optional[int]:
        """Return the row of the last ``/joint_states`` (None before the first)."""
        return len(self.columns['time_s']) - 1 if self.columns['time_s'] else None

    def new_row(self, stamp_ns: int, phase: str) -> int:
        for name in COLUMNS:
            self.columns[name].append(self.held.get(name))
        row = len(self.columns['time_s']) - 1
        self.columns['time_s'][row] = stamp_ns * 1e-9
        self.columns['phase'][row] = phase
        self.rows_by_stamp[stamp_ns] = row
        for column, value in self.pending.pop(stamp_ns, []):
            self.columns[column][row] = value
        return row

    def stamped(self, stamp_ns: int, column: str, value: float) -> None:
        """Put a stamped value in the row of its stamp, or keep it until that row exists."""
        row = self.rows_by_stamp.get(stamp_ns)
        if row is None:
            self.pending.setdefault(stamp_ns, []).append((column, value))
        else:
            self.columns[column][row] = value

    def put(self, row: Optional[int], name: str, value: Any) -> None:
        if name in self.held:
            self.held[name] = value
        if row is not None:
            self.columns[name][row] = value


def joint_tables(path: str, joints: Optional[Sequence[str]] = None
                 ) -> dict[str, dict[str, list[Any]]]:
    """
    Return the tidy table of each joint: ``{joint: {column: [values]}}``.

    :param path: a bag directory or one ``.mcap`` file.
    :param joints: the joints (default every joint of the bag).
    :raises BagError: for an unreadable bag, one without ``/joint_states`` or clock, or an
        unknown joint.
    """
    summary = bag_summary(path)
    require_clock(summary, path)
    if not summary['topics'].get(JOINT_STATES, {}).get('count'):
        raise BagError('bag {} has no {} messages: the per-joint tables have one row per '
                       '{} message'.format(path, JOINT_STATES, JOINT_STATES))
    known = bag_joints(summary)
    if joints is None:
        joints = known
    unknown = [j for j in joints if j not in known]
    if unknown:
        raise BagError('joint(s) not in bag {}: {} (joints: {})'.format(
            path, ', '.join(unknown), ', '.join(known) or 'none'))
    phase_at = _phase_finder(summary['custom_data'])
    tables = {joint: _Table() for joint in joints}
    by_topic: dict[str, tuple[str, str]] = {}
    for joint in joints:
        for leaf in JOINT_LEAVES:
            by_topic['/exo/{}/{}'.format(joint, leaf)] = (joint, leaf)
    wanted = [name for name in [JOINT_STATES, MODE, INTERACTION] + list(by_topic)
              if name in summary['topics']]
    # The most frequent types are unpacked from their CDR bytes: several times faster.
    from exo_pneumatic.wire import cdr
    for topic, type_name, _, msg in iter_messages(path, wanted, RAW_TYPES, summary,
                                                  written_order=True):
        if type_name == FLOAT64:
            msg = _Float64(cdr.unpack_float64(msg))
        elif type_name == FLUID_PRESSURE:
            sec, nanosec, pressure, _ = cdr.unpack_fluid_pressure(msg)
            msg = _FluidPressure(sec * 1000000000 + nanosec, pressure)
        if topic == JOINT_STATES:
            stamp = _stamp_ns(msg)
            names = list(msg.name)
            phase = phase_at(stamp * 1e-9)
            for joint, table in tables.items():
                if joint not in names:
                    continue
                i = names.index(joint)
                new = table.new_row(stamp, phase)
                for field, column in (('position', 'position_rad'),
                                      ('velocity', 'velocity_rad_s'),
                                      ('effort', 'plant_effort_nm')):
                    values = getattr(msg, field)
                    table.columns[column][new] = float(values[i]) if i < len(values) else None
            continue
        if topic == MODE:
            for table in tables.values():
                table.put(table.last_row, 'mode', str(msg.data))
            continue
        if topic == INTERACTION:
            stamp = _stamp_ns(msg)
            for name, value in zip(msg.name, msg.effort):
                if name in tables:
                    tables[name].stamped(stamp, 'interaction_nm', float(value))
            continue
        joint, leaf = by_topic[topic]
        table = tables[joint]
        row = table.last_row
        if leaf in ('pressure_a', 'pressure_b'):
            table.stamped(_stamp_ns(msg), leaf + '_pa', float(msg.fluid_pressure))
        elif leaf == 'pressure_targets':
            data = list(msg.data)
            table.put(row, 'pressure_a_target_pa', float(data[0]) if data else None)
            table.put(row, 'pressure_b_target_pa', float(data[1]) if len(data) > 1 else None)
        elif leaf == 'valves':
            codes = list(bytes(msg.data) if isinstance(msg.data, (bytes, bytearray))
                         else msg.data)
            table.put(row, 'valve_a', int(codes[0]) if codes else None)
            table.put(row, 'valve_b', int(codes[1]) if len(codes) > 1 else None)
        elif leaf == 'effort':
            table.put(row, 'effort_nm', float(msg.data))
        elif leaf == 'stiffness':
            table.put(row, 'stiffness_nm_per_rad', float(msg.data))
        elif leaf == 'set_position':
            table.put(row, 'set_position_rad', float(msg.data))
        else:
            table.put(row, 'drive_state', str(msg.data))
    return {joint: table.columns for joint, table in tables.items()}


def _csv_cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return '' if math.isnan(value) else repr(value)
    return str(value)


def write_tables(path: str, out_dir: str, joints: Optional[Sequence[str]] = None,
                 fmt: str = 'csv') -> list[str]:
    """
    Write one table per joint, ``<out_dir>/<joint>.csv`` (or ``.parquet``).

    :param fmt: ``csv`` or ``parquet`` (needs pyarrow).
    :returns: the paths written.
    :raises BagError: as :func:`joint_tables`, for an unknown format, or without pyarrow for
        Parquet (checked before the bag is read).
    """
    if fmt not in FORMATS:
        raise BagError('format must be one of {}, got {!r}'.format(', '.join(FORMATS), fmt))
    writer_of: Any = None
    if fmt == 'parquet':
        try:
            import pyarrow
            import pyarrow.parquet
            writer_of = pyarrow.parquet.write_table
        except ImportError as error:
            raise BagError('--format parquet needs pyarrow ({}): pip install pyarrow, or the '
                           'parquet extra (pip install exo_pneumatic[parquet]); --format csv '
                           'needs nothing more'.format(error)) from None
    tables = joint_tables(path, joints)
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for joint, columns in tables.items():
        target = os.path.join(out_dir, '{}.{}'.format(joint, fmt))
        if writer_of is not None:
            arrays = {}
            for name in COLUMNS:
                if name in TEXT_COLUMNS:
                    kind = pyarrow.string()
                elif name in INTEGER_COLUMNS:
                    kind = pyarrow.uint8()
                else:
                    kind = pyarrow.float64()
                arrays[name] = pyarrow.array(columns[name], type=kind)
            writer_of(pyarrow.table(arrays), target)
        else:
            with open(target, 'w', newline='', encoding='utf-8') as stream:
                writer = csv.writer(stream)
                writer.writerow(COLUMNS)
                for row in zip(*(columns[name] for name in COLUMNS)):
                    writer.writerow([_csv_cell(value) for value in row])
        written.append(target)
    return written
