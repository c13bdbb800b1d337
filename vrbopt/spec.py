"""Show specs: YAML -> a validated, frozen :class:`Show` (the only module that imports pydantic).

Every problem is reported, one line each, with its place in the spec (``keyframes[3].t_s: ...``).
Every unit conversion happens here (degrees to radians, inertia vectors to matrices); everything
downstream is SI. The VRB's min-snap problem is built here too, so anything the solver would
reject as bad data is reported by ``vrbopt validate`` with its place.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator, model_validator
from scipy.spatial import cKDTree

from .checks import TOLERANCE
from .errors import SpecError
from .spline import MinSnapProblem, make_problem
from .transitions.registry import DEFAULT_METHOD, REGISTRY
from .transitions.registry import VERSION as REGISTRY_VERSION
from .vehicle import PRESETS, ControllerGains, MotionLimits, VehicleModel, check_layout

FORMAT = "vrbopt-show/1"
COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
DERIVATIVE_NAMES = ("velocity", "acceleration", "jerk", "snap")
#: Vehicle and formation names: letters, digits, '_', '.', '-' (safe as file names and CSV cells).
NAME_PATTERN = r"^[A-Za-z0-9_.-]*[A-Za-z0-9_-][A-Za-z0-9_.-]*$"  # not only dots ("." or ".."): names become file names
#: Keyframe pitch within this of +-90 degrees draws a warning (Euler angles are singular there).
PITCH_WARNING_DEG = 80.0

# Caps on what a spec may ask for, checked before anything is allocated (docs/command-line.md, "Limits").
#: Largest spec file read (bytes), and the most values it may expand to (YAML aliases share nodes,
#: which validation copies: a short file can otherwise describe millions of vehicles). PyYAML
#: parses ~0.35 MB/s here even with libyaml (a Python object per scalar): 6 MB of keyframes
#: parse and validate in about 20 s (docs/command-line.md, "Limits"); a spec written as JSON parses in a second.
MAX_SPEC_BYTES, MAX_SPEC_VALUES = 6_000_000, 2_000_000
MAX_VEHICLES, MAX_KEYFRAMES, MAX_STEPS = 20_000, 100_000, 100_000  # teams: see docs/command-line.md (Limits)
#: Keyframe times beyond this (s) lose resolution as float64 seconds at the check rates: refused.
MAX_ABS_TIME_S = 1e6
#: Longest show (s).
MAX_SHOW_S = 86_400.0
#: Setpoint rows (samples x vehicles): the tables are streamed (memory does not grow with them);
#: this bounds the file, about 500 bytes a row (``SETPOINT_ROW_BYTES``), so 50 GB.
MAX_OUTPUT_ROWS = 100_000_000
#: Bytes of a setpoint row as written (470-480 on the shipped shows, 520 at most seen), for the
#: free-space check before solving.
SETPOINT_ROW_BYTES = 500
#: Check-grid samples x vehicles (the work of the checks, not their memory, which is chunked).
MAX_CHECK_SAMPLES = 200_000_000
#: Problems listed; the rest are counted.
MAX_PROBLEMS = 50
#: Setpoint samples every phase must hold at least: a phase the table samples once or never is a
#: phase the vehicles' setpoints cannot show (and a degenerate duration, 1e-9 s, is refused here
#: instead of costing minutes of certification).
MIN_PHASE_SAMPLES = 2
#: Highest setpoint rate accepted (Hz).
MAX_RATE_HZ = 10000.0
#: Mixers worse conditioned than this cannot be inverted reliably: bad input.
MAX_MIXER_CONDITION = 1e8
#: A show farther than this from the origin draws a warning with the float32 resolution there.
FAR_FROM_ORIGIN_M = 1000.0

#: Every number of a spec lies within +-MAX_MAGNITUDE in its SI (or degree) unit: beyond it nothing
#: physical is described, and squares of coordinates would start to lose the certificates' tolerance.
MAX_MAGNITUDE = 1e6
Finite = Annotated[float, Field(ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, le=MAX_MAGNITUDE, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, le=MAX_MAGNITUDE, allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class GainsSpec(_Strict):
    position_rad_s: Positive | None = None
    attitude_rad_s: Positive | None = None
    damping: Positive | None = None


class VehicleSpec(_Strict):
    preset: str | None = None  # a registered preset (vrbopt.vehicle.PRESETS)
    mass_kg: Positive | None = None
    inertia_kgm2: list[Finite] | list[list[Finite]] | None = None  # shape checked with the vehicle
    arm_length_m: Positive | None = None
    layout: str | None = None  # a quadrotor layout (vrbopt.vehicle.LAYOUTS); others refused by check_layout
    spins: Annotated[list[Literal[1, -1]], Field(min_length=4, max_length=4)] | None = None
    torque_to_thrust_m: Positive | None = None
    rotor_force_min_n: NonNegative | None = None
    rotor_force_max_n: Positive | None = None
    max_body_rate_dps: Positive | None = None
    max_tilt_deg: Annotated[float, Field(gt=0, le=180, allow_inf_nan=False)] | None = None
    rotor_lag_s: NonNegative | None = None
    drag_nspm: NonNegative | None = None
    vertical_radius_m: Positive | None = None  # least vertical (downwash) clearance radius per vehicle
    max_speed_xy_mps: Positive | None = None
    max_climb_mps: Positive | None = None
    max_descent_mps: Positive | None = None
    max_acceleration_mps2: Positive | None = None
    ceiling_m: Finite | None = None
    gains: GainsSpec | None = None

    _known_preset = field_validator("preset")(classmethod(lambda cls, v: _registered_preset(v)))
    _known_layout = field_validator("layout")(classmethod(lambda cls, v: _quadrotor_layout(v)))


class ClearanceSpec(_Strict):
    horizontal_m: Positive
    vertical_m: Positive | None = None  # None: the preset's vertical radius or horizontal_m, the larger


class GeofenceSpec(_Strict):
    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> GeofenceSpec:
        for axis, lo, hi in zip("xyz", self.min_m, self.max_m):
            if not lo < hi:
                raise ValueError(f"min_m.{axis} = {lo:g} m is not below max_m.{axis} = {hi:g} m")
        return self


class TeamMember(_Strict):
    name: Annotated[str, Field(pattern=NAME_PATTERN, max_length=64)]
    clearance_m: Positive | None = None  # the horizontal radius (and the vertical one unless set)
    clearance: ClearanceSpec | None = None
    slot: Annotated[int, Field(ge=0)]
    color: Annotated[list[Annotated[int, Field(ge=0, le=255)]], Field(min_length=3, max_length=3)] | None = None
    uri: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^\S+$")] | None = None  # e.g. radio://0/80/2M/E7E7E7E701

    @model_validator(mode="after")
    def _one_clearance(self) -> TeamMember:
        if (self.clearance_m is None) == (self.clearance is None):
            raise ValueError("give exactly one of 'clearance_m' or 'clearance: {horizontal_m, vertical_m}'")
        return self

    @property
    def horizontal_m(self) -> float:
        return self.clearance.horizontal_m if self.clearance is not None else float(self.clearance_m)  # type: ignore[arg-type]


class Derivative(_Strict):
    x: Finite | None = None
    y: Finite | None = None
    z: Finite | None = None
    roll: Finite | None = None
    pitch: Finite | None = None
    yaw: Finite | None = None


class Keyframe(_Strict):
    t_s: Finite
    position_m: Vec3
    euler_deg: Vec3
    velocity: Derivative | None = None
    acceleration: Derivative | None = None
    jerk: Derivative | None = None
    snap: Derivative | None = None
    pin: bool = False  # vrbopt retime keeps this keyframe's time (a beat of the music)


class Step(_Strict):
    hold: str | None = None
    transition: str | None = None
    duration_s: Positive
    method: str | None = None  # a registered transition method (vrbopt.transitions.registry)
    assignment: Literal["optimal", "keep"] | list[Annotated[int, Field(ge=0)]] | None = None

    _known_method = field_validator("method")(classmethod(lambda cls, v: _registered_method(v)))

    @model_validator(mode="after")
    def _one_kind(self) -> Step:
        if (self.hold is None) == (self.transition is None):
            raise ValueError("give exactly one of 'hold' or 'transition'")
        if self.hold is not None and (self.method is not None or self.assignment is not None):
            raise ValueError("'method' and 'assignment' belong to transitions only")
        return self


def _registered_method(name: str | None) -> str | None:
    if name is not None and name not in REGISTRY:
        raise ValueError(f"unknown transition method {name!r} (choose from {', '.join(REGISTRY)})")
    return name


def _quadrotor_layout(layout: str | None) -> str | None:
    if layout is not None and (why := check_layout(layout)):
        raise ValueError(why)
    return layout


def _registered_preset(name: str | None) -> str | None:
    if name is not None and name not in PRESETS:
        raise ValueError(f"unknown vehicle preset {name!r} (choose from {', '.join(PRESETS)})")
    return name


class SplineSpec(_Strict):
    degree: Annotated[int, Field(ge=1, le=15)] | None = None
    cost_order: Annotated[int, Field(ge=1, le=6)] = 4
    rest_at_ends: bool = True
    floor_z_m: Finite | None = None
    box_m: GeofenceSpec | None = None  # keep the VRB origin inside this box (Bernstein bounds)


class OutputSpec(_Strict):
    rate_hz: Annotated[float, Field(gt=0, le=MAX_RATE_HZ, allow_inf_nan=False)] = 100.0
    check_rate_hz: Annotated[float, Field(gt=0, le=100000, allow_inf_nan=False)] = 500.0


class ShowSpec(_Strict):
    """The spec's top level; ``transitions`` is added from the method registry
    (:func:`show_model`), so a registered method's options are validated like the rest."""

    format: Literal["vrbopt-show/1"]
    name: Annotated[str, Field(min_length=1, max_length=200)]
    description: str | None = None
    vehicle: VehicleSpec
    team: Annotated[list[TeamMember], Field(min_length=1)]
    formations: Annotated[dict[Annotated[str, Field(pattern=NAME_PATTERN)], Annotated[list[Vec3], Field(min_length=1)]],
                          Field(min_length=1)]
    keyframes: Annotated[list[Keyframe], Field(min_length=2)]
    sequence: Annotated[list[Step], Field(min_length=1)]
    ground_z_m: Finite | None = 0.0  # every vehicle stays above it (null: no floor)
    geofence: GeofenceSpec | None = None  # every vehicle's centre stays inside it
    spline: SplineSpec = SplineSpec()
    output: OutputSpec = OutputSpec()
    transitions: Any = None  # the registry's blocks: see show_model()


_MODELS: dict[int, type[ShowSpec]] = {}


def show_model() -> type[ShowSpec]:
    """The spec's model with a ``transitions`` block made of ``default_method`` and one block per
    registered method (its options model), rebuilt when a method registers."""
    version = REGISTRY_VERSION[0]
    if version not in _MODELS:
        fields: dict[str, Any] = {"default_method": (str, DEFAULT_METHOD)}
        fields.update({name: (entry.options, entry.options()) for name, entry in REGISTRY.items()})
        checks: dict[str, Any] = {
            "_known_default": field_validator("default_method")(classmethod(lambda cls, v: _registered_method(v)))}
        transitions = create_model("TransitionsSpec", __base__=_Strict, __validators__=checks, **fields)
        _MODELS.clear()
        _MODELS[version] = create_model("ShowSpec", __base__=ShowSpec, transitions=(transitions, transitions()))
    return _MODELS[version]


# ------------------------------------------------------------------------------------ the result
@dataclass(frozen=True)
class Phase:
    """One entry of the sequence, with its time window.

    ``assignment`` (transitions only): ``"optimal"`` (minimum total squared distance), ``"keep"``
    (every vehicle keeps its slot index) or a tuple giving each vehicle's slot (team order).
    """

    kind: Literal["hold", "transition"]
    formation: str
    start_s: float
    end_s: float
    method: str | None  # transitions only
    assignment: str | tuple[int, ...] | None = None


@dataclass(frozen=True, eq=False)
class Show:
    """A validated show in SI units (angles in radians)."""

    name: str
    vehicle: VehicleModel
    vehicle_names: tuple[str, ...]
    clearance_m: np.ndarray  # (N,) horizontal clearance radii, m
    initial_slots: np.ndarray  # (N,) slot of each vehicle in the first formation
    formations: dict[str, np.ndarray]  # name -> (N, 3) m
    keyframe_times_s: np.ndarray  # (M,)
    vrb_problem: MinSnapProblem  # the six coordinates x, y, z (m), roll, pitch, yaw (rad) through the keyframes
    phases: tuple[Phase, ...]
    floor_z_m: float | None  # bound on the VRB origin's z in the spline QP (None: unbounded)
    ground_z_m: float | None  # every vehicle stays above it, certified (None: no floor)
    rate_hz: float
    check_rate_hz: float
    warnings: tuple[str, ...]
    method_options: dict  # transition method name -> options
    colours: dict  # vehicle name -> (r, g, b) 0..255, for the vehicles that give one
    uris: dict  # vehicle name -> the vehicle's link address (Crazyflie URI), for the vehicles that give one
    clearance_vertical_m: np.ndarray | None = None  # (N,) vertical radii, m (None: spheres)
    box_m: tuple | None = None  # spline.box_m as (min (3,), max (3,)), m

    @property
    def n_vehicles(self) -> int:
        return len(self.vehicle_names)


# ------------------------------------------------------------------------------------- loading
class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """SafeLoader that refuses duplicate mapping keys instead of keeping the last one; libyaml's
    parser where PyYAML has it (10x faster: a spec at the 20 MB cap parses in seconds, not minutes)."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(None, None, f"found unhashable key {key!r}", key_node.start_mark) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first at line {seen[key] + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


class _JsonError(ValueError):
    def __init__(self, msg: str, lineno: int = 0, colno: int = 0):
        super().__init__(msg)
        self.msg, self.lineno, self.colno = msg, lineno, colno


def _unique_pairs(pairs: list) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _JsonError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _json(text: str):
    """A spec written as JSON (a YAML document too, parsed 20x faster by the json module), with
    the YAML path's rules: duplicate keys refused, no NaN or Infinity."""
    def no_constant(name: str):
        raise _JsonError(f"{name} is not a number a spec may hold")

    try:
        return json.loads(text, object_pairs_hook=_unique_pairs, parse_constant=no_constant)
    except json.JSONDecodeError as exc:
        raise _JsonError(exc.msg, exc.lineno, exc.colno) from None
    except RecursionError:
        raise _JsonError("nested too deeply") from None


def _resolve(self, kind, value, implicit):
    """PyYAML's tag resolution, remembered per scalar text for the load: it tries up to a dozen
    regular expressions per scalar in Python (half of the time of loading a 10 MB spec), and
    specs repeat their scalars (keys, 0, 1, 0.5) a great deal."""
    if kind is not yaml.ScalarNode or not implicit[0]:
        return yaml.resolver.Resolver.resolve(self, kind, value, implicit)
    cache = self.__dict__.setdefault("_tags", {})
    key = (value, implicit[1])
    tag = cache.get(key)
    if tag is None:
        tag = yaml.resolver.Resolver.resolve(self, kind, value, implicit)
        if len(cache) < 200_000:
            cache[key] = tag
    return tag


_UniqueKeyLoader.resolve = _resolve

# YAML 1.1 (PyYAML's default) reads yes/no/on/off/y/n as booleans, so a formation named "off"
# became False. Booleans are only true and false here (YAML 1.2's core schema); every other word
# stays the string the user typed (a boolean option still takes "yes": pydantic reads it as True).
_UniqueKeyLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))


def _is_branch_tag(part) -> bool:
    """Pydantic puts union-branch and validator tags (``list[float]``, ``function-after[...]``)
    into error locations; they are not places in the spec (names cannot contain brackets)."""
    return isinstance(part, str) and ("[" in part or part.startswith(("function-", "nullable")))


def _place(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not _is_branch_tag(part):
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _pydantic_problems(exc: ValidationError) -> list[str]:
    lines, seen = [], set()
    for err in exc.errors():
        place = _place(err["loc"])
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "missing"
        else:
            msg = err["msg"].removeprefix("Value error, ")
            if "input" in err and err["type"] != "value_error" and not isinstance(err["input"], (dict, list)):
                msg += f" (got {err['input']!r})"
                if isinstance(err["input"], str) and _reads_as_number(err["input"]):
                    msg += f"; YAML 1.1 reads {err['input']} as a string: write it with a decimal point, e.g. 1.0e3"
        line = f"{place}: {msg}"
        if line not in seen:  # unions report each branch; one line per place and message
            seen.add(line)
            lines.append(line)
    return lines


def _reads_as_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _count_values(data, limit: int) -> int:
    """Values the data expands to (aliases counted every time they are used), up to ``limit + 1``."""
    count, stack = 0, [data]
    while stack and count <= limit:
        item = stack.pop()
        count += 1
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return count


def read_spec_text(path: str | Path) -> str:
    """A spec file's text; a missing, unreadable, too large or non-UTF-8 file is a SpecError
    naming it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_SPEC_BYTES + 1)  # at most the cap, whatever the file is (/dev/zero)
    except FileNotFoundError:
        raise SpecError([f"{path}: no such file"]) from None
    except OSError as exc:
        raise SpecError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError([f"{path}: larger than {MAX_SPEC_BYTES // 1_000_000} MB, the largest spec read"])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError([f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})"]) from None


def load_yaml(path: str | Path) -> dict:
    """Read a spec file as plain data; every problem (missing, unreadable, too large, syntax,
    duplicate or unhashable keys, nesting, alias expansion) is a SpecError naming the file."""
    return parse_text(read_spec_text(path), path)


def parse_text(text: str, path: str | Path) -> dict:
    """A spec's text (YAML, or JSON) as plain data; problems are SpecErrors naming ``path``."""
    try:
        data = _json(text) if text.lstrip().startswith("{") else yaml.load(text, Loader=_UniqueKeyLoader)
    except _JsonError as exc:
        where = f"line {exc.lineno}, column {exc.colno}: " if exc.lineno else ""
        raise SpecError([f"{path}: {where}{exc.msg}"]) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError([f"{path}: {where}: {problem}"]) from None
    except RecursionError:
        raise SpecError([f"{path}: nested too deeply"]) from None
    if not isinstance(data, dict):
        raise SpecError([f"{path}: the spec must be a mapping at the top level"])
    if _count_values(data, MAX_SPEC_VALUES) > MAX_SPEC_VALUES:
        raise SpecError([f"{path}: expands to more than {MAX_SPEC_VALUES} values (YAML aliases?); "
                         "write the show out or split it"])
    return data


def load_show(path: str | Path) -> Show:
    """Load and validate a show spec file. Raises :class:`SpecError` listing every problem."""
    return parse_show(load_yaml(path))


def _capped(problems: list[str]) -> list[str]:
    if len(problems) <= MAX_PROBLEMS:
        return problems
    return problems[:MAX_PROBLEMS] + [f"... and {len(problems) - MAX_PROBLEMS} more problems"]


def _sizes(data: dict) -> list[str]:
    """Problems with the spec's size, checked before validation copies anything."""
    problems = []
    for key, cap in (("team", MAX_VEHICLES), ("keyframes", MAX_KEYFRAMES), ("sequence", MAX_STEPS)):
        if isinstance(data.get(key), list) and len(data[key]) > cap:
            problems.append(f"{key}: {len(data[key])} entries, more than the {cap} supported")
    return problems


def parse_show(data: dict) -> Show:
    """Validate plain spec data into a :class:`Show`. Raises :class:`SpecError` listing every problem."""
    if size_problems := _sizes(data):
        raise SpecError(size_problems)
    try:
        spec = show_model().model_validate(data)
    except ValidationError as exc:
        raise SpecError(_capped(_pydantic_problems(exc))) from None
    except RecursionError:
        raise SpecError(["(top level): nested too deeply"]) from None
    problems: list[str] = []
    vehicle = _resolve_vehicle(spec.vehicle, problems)
    names, radii, slots = _resolve_team(spec.team, problems)
    vertical = _vertical_radii(spec.team, vehicle)
    if vehicle is not None and spec.geofence is not None:
        vehicle = replace(vehicle, motion=replace(vehicle.motion, geofence_m=(tuple(spec.geofence.min_m),
                                                                              tuple(spec.geofence.max_m))))
    formations = _resolve_formations(spec.formations, radii, problems)
    times = np.array([k.t_s for k in spec.keyframes])
    problem = _vrb_problem(spec, times, problems)
    phases = _resolve_sequence(spec, times, formations, problems)
    if spec.output.check_rate_hz < spec.output.rate_hz:
        problems.append(
            f"output.check_rate_hz: {spec.output.check_rate_hz:g} Hz is below output.rate_hz = {spec.output.rate_hz:g} Hz"
        )
    problems += _resources(spec, times)
    problems += phase_sampling(phases, spec.output.rate_hz, "output.rate_hz")
    if problems or vehicle is None or problem is None:
        raise SpecError(_capped(problems))
    return Show(
        name=spec.name,
        vehicle=vehicle,
        vehicle_names=tuple(names),
        clearance_m=radii,
        initial_slots=np.array(slots),
        formations=formations,
        keyframe_times_s=times,
        vrb_problem=problem,
        phases=tuple(phases),
        floor_z_m=spec.spline.floor_z_m,
        ground_z_m=spec.ground_z_m,
        rate_hz=spec.output.rate_hz,
        check_rate_hz=spec.output.check_rate_hz,
        warnings=tuple(_keyframe_warnings(spec.keyframes) + _far_from_origin(spec, formations)),
        colours={m.name: tuple(m.color) for m in spec.team if m.color is not None},
        uris={m.name: m.uri for m in spec.team if m.uri is not None},
        method_options={name: getattr(spec.transitions, name).model_dump() for name in REGISTRY},
        clearance_vertical_m=vertical,
        box_m=None if spec.spline.box_m is None else (tuple(spec.spline.box_m.min_m), tuple(spec.spline.box_m.max_m)),
    )


def _vertical_radii(team: list[TeamMember], vehicle: VehicleModel | None) -> np.ndarray | None:
    """(N,) vertical clearance radii, m: a member's ``clearance.vertical_m``, else the larger of its
    horizontal radius and the preset's ``vertical_radius_m``; None when every one equals its
    horizontal radius (the clearance is a sphere: the checks are those of spheres, same bits)."""
    preset_v = vehicle.vertical_radius_m if vehicle is not None else None
    out = []
    for m in team:
        h = m.horizontal_m
        given = m.clearance.vertical_m if m.clearance is not None else None
        out.append(given if given is not None else max(h, preset_v) if preset_v is not None else h)
    radii = np.array(out, dtype=float)
    horizontal = np.array([m.horizontal_m for m in team], dtype=float)
    return None if np.array_equal(radii, horizontal) else radii


def _resolve_team(team: list[TeamMember], problems: list[str]) -> tuple[list[str], np.ndarray, list[int]]:
    """Names, clearance radii (N,) m and initial slots; unique names and slots in range."""
    n = len(team)
    names = [m.name for m in team]
    first_name: dict[str, int] = {}  # by the name in lower case: names become file names, and
    for i, m in enumerate(team):    # case-insensitive file systems would merge UAV1 and uav1
        j = first_name.setdefault(m.name.lower(), i)
        if j != i:
            same = "is already used by" if names[j] == m.name else f"differs only in case from {names[j]!r} of"
            problems.append(f"team[{i}].name: {m.name!r} {same} team[{j}] (names become file names, which "
                            "collide on case-insensitive file systems)")
    slots = [m.slot for m in team]
    first_slot: dict[int, int] = {}
    for i, m in enumerate(team):
        if m.slot >= n:
            problems.append(f"team[{i}].slot: {m.slot} is out of range (the team has {n} vehicles: 0..{n - 1})")
        elif (j := first_slot.setdefault(m.slot, i)) != i:
            problems.append(f"team[{i}].slot: {m.slot} is already taken by team[{j}]")
    return names, np.array([m.horizontal_m for m in team]), slots


def _resolve_formations(spec_formations: dict, radii: np.ndarray, problems: list[str]) -> dict[str, np.ndarray]:
    """Formation name -> (N, 3) slots, m; one slot per vehicle, every pair far enough apart."""
    n = radii.size
    # any vehicle may end up in any slot: the two largest radii bound every pair
    worst_pair = float(np.sum(np.sort(radii)[-2:])) if n > 1 else 0.0
    formations = {}
    for fname, fslots in spec_formations.items():
        arr = np.array(fslots, dtype=float)
        formations[fname] = arr
        if len(fslots) != n:
            problems.append(f"formations.{fname}: has {len(fslots)} slots, the team has {n} vehicles")
            continue
        for i, j, d in _close_slots(arr, worst_pair - TOLERANCE, MAX_PROBLEMS):
            problems.append(
                f"formations.{fname}: slots {i} and {j} are {d:.4g} m apart, "
                f"clearance needs {worst_pair:.4g} m"
            )
    return formations


def _close_slots(slots: np.ndarray, reach: float, most: int) -> list[tuple[int, int, float]]:
    """Up to ``most`` pairs (i < j, in order) of slots closer than ``reach`` (m), with their
    distance: nearest neighbours from a k-d tree first (N log N, no N x N array: 10,000 slots
    validate in a fraction of a second), then the neighbours of the offending slots only."""
    if slots.shape[0] < 2 or reach <= 0:
        return []
    tree = cKDTree(slots)
    nearest, _ = tree.query(slots, k=2)
    out: list[tuple[int, int, float]] = []
    for i in np.flatnonzero(nearest[:, 1] < reach):
        for j in sorted(tree.query_ball_point(slots[i], np.nextafter(reach, 0.0))):
            if j > i:
                d = float(np.linalg.norm(slots[i] - slots[j]))
                if d < reach:
                    out.append((int(i), int(j), d))
                    if len(out) >= most:
                        return out
    return out


def _keyframe_arrays(spec: ShowSpec, times: np.ndarray, problems: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe values (M, 6) and derivatives (M, 4, 6) in SI (NaN = free)."""
    kf = spec.keyframes
    for j in range(1, len(kf)):
        if not times[j] > times[j - 1]:
            problems.append(f"keyframes[{j}].t_s: {times[j]:g} s is not after keyframes[{j - 1}].t_s = {times[j - 1]:g} s")
    values = np.array([k.position_m + [math.radians(a) for a in k.euler_deg] for k in kf])
    derivs = np.full((len(kf), 4, 6), np.nan)
    for j, k in enumerate(kf):
        for order, dname in enumerate(DERIVATIVE_NAMES):
            d = getattr(k, dname)
            if d is None:
                continue
            for c, cname in enumerate(COORDINATES):
                v = getattr(d, cname)
                if v is not None:
                    derivs[j, order, c] = v if c < 3 else math.radians(v)
            if 0 < j < len(kf) - 1 and order + 1 > spec.spline.cost_order:
                problems.append(
                    f"keyframes[{j}].{dname}: interior keyframes may fix derivatives up to order "
                    f"{spec.spline.cost_order} (spline.cost_order)"
                )
    return values, derivs


def _leaves_floor(vz: float, j: int, m: int) -> bool:
    """Whether a vertical velocity ``vz`` pinned at keyframe ``j`` of ``m``, on the floor, takes
    the trajectory below it: going up there means coming from below (unless it is the first
    keyframe), going down means going below (unless it is the last)."""
    if np.isnan(vz) or vz == 0:
        return False
    return (vz > 0 and j > 0) or (vz < 0 and j < m - 1)


def _vrb_problem(spec: ShowSpec, times: np.ndarray, problems: list[str]) -> MinSnapProblem | None:
    """The VRB's min-snap problem (six coordinates), or None with its problems reported."""
    n_before = len(problems)
    values, derivs = _keyframe_arrays(spec, times, problems)
    if len(problems) > n_before:
        return None
    sp = spec.spline
    lower = upper = None
    if sp.box_m is not None:
        lower = np.array([*sp.box_m.min_m, np.nan, np.nan, np.nan])
        upper = np.array([*sp.box_m.max_m, np.nan, np.nan, np.nan])
        for j, x in enumerate(values[:, :3]):
            for a, axis in enumerate("xyz"):
                if not lower[a] - TOLERANCE <= x[a] <= upper[a] + TOLERANCE:
                    problems.append(f"keyframes[{j}].position_m: {axis} = {x[a]:g} m is outside spline.box_m "
                                    f"({lower[a]:g} .. {upper[a]:g} m): no trajectory through it stays inside")
        if len(problems) > n_before:
            return None
    if sp.floor_z_m is not None:
        if lower is None:
            lower = np.full(6, np.nan)
        lower[2] = sp.floor_z_m if np.isnan(lower[2]) else max(lower[2], sp.floor_z_m)
        for j, z in enumerate(values[:, 2]):
            if z < sp.floor_z_m - TOLERANCE:
                problems.append(f"keyframes[{j}].position_m: z = {z:g} m is below spline.floor_z_m = "
                                f"{sp.floor_z_m:g} m (no trajectory through it stays above the floor)")
            elif z <= sp.floor_z_m + TOLERANCE and _leaves_floor(derivs[j, 0, 2], j, len(values)):
                problems.append(f"keyframes[{j}].velocity.z: {derivs[j, 0, 2]:g} m/s at the floor "
                                f"(spline.floor_z_m = {sp.floor_z_m:g} m) takes the trajectory below it")
        if len(problems) > n_before:
            return None
    try:
        return make_problem(times, values, derivs, cost_order=sp.cost_order,
                            rest_order=sp.cost_order if sp.rest_at_ends else 0, degree=sp.degree, lower=lower,
                            upper=upper)
    except SpecError as exc:
        problems.extend(f"spline: {p}" for p in exc.problems)
        return None


def phase_sampling(phases: list[Phase] | tuple[Phase, ...], rate_hz: float, where: str) -> list[str]:
    """A problem naming the shortest phase when the setpoint rate leaves it fewer than
    :data:`MIN_PHASE_SAMPLES` samples (duration x rate >= 2 puts two grid points in it wherever
    the grid falls); empty otherwise."""
    if not phases:
        return []
    i, short = min(enumerate(phases), key=lambda ip: ip[1].end_s - ip[1].start_s)
    duration = short.end_s - short.start_s
    if duration * rate_hz >= MIN_PHASE_SAMPLES:
        return []
    need = MIN_PHASE_SAMPLES / duration if duration > 0 else np.inf
    fix = (f"raise the rate to at least {need:.4g} Hz or lengthen the phase" if need <= MAX_RATE_HZ
           else f"lengthen the phase to at least {MIN_PHASE_SAMPLES / MAX_RATE_HZ:g} s (rates stop at {MAX_RATE_HZ:g} Hz)")
    return [f"{where}: {rate_hz:g} Hz leaves fewer than {MIN_PHASE_SAMPLES} setpoint samples in sequence[{i}] "
            f"({short.kind} {short.formation}, {duration:.6g} s): {fix}"]


def output_rows(show: Show) -> float:
    """Setpoint rows (samples x vehicles) of a show's tables."""
    span = float(show.keyframe_times_s[-1] - show.keyframe_times_s[0])
    return (span * show.rate_hz + 1) * show.n_vehicles


def _resources(spec: ShowSpec, times: np.ndarray) -> list[str]:
    """Problems with the time range and the memory the outputs would need (estimated up front)."""
    problems = []
    for j, t in enumerate(times):
        if abs(t) > MAX_ABS_TIME_S:
            problems.append(f"keyframes[{j}].t_s: {t:g} s is beyond +-{MAX_ABS_TIME_S:g} s (count time from the show's start)")
            break
    span = float(times[-1] - times[0]) if times.size > 1 else 0.0
    if span > MAX_SHOW_S:
        problems.append(f"keyframes: the show lasts {span:g} s, more than the {MAX_SHOW_S:g} s supported")
    checks = (span * spec.output.check_rate_hz + 1) * len(spec.team)
    if checks > MAX_CHECK_SAMPLES:
        problems.append(f"output.check_rate_hz: {spec.output.check_rate_hz:g} Hz x {span:g} s x {len(spec.team)} vehicles "
                        f"is {checks:.3g} checked samples, more than the {MAX_CHECK_SAMPLES:g} supported")
    rows = (span * spec.output.rate_hz + 1) * len(spec.team)
    if rows > MAX_OUTPUT_ROWS:
        problems.append(f"output.rate_hz: {spec.output.rate_hz:g} Hz x {span:g} s x {len(spec.team)} vehicles is "
                        f"{rows:.3g} setpoint rows, more than the {MAX_OUTPUT_ROWS:g} supported (about "
                        f"{SETPOINT_ROW_BYTES} bytes each on disk): lower the rate or split the show")
    return problems


def _far_from_origin(spec: ShowSpec, formations: dict) -> list[str]:
    reach = max((float(np.abs(f).max()) for f in formations.values() if f.size), default=0.0)
    far = max(float(np.abs(np.array(k.position_m)).max()) for k in spec.keyframes) + reach
    if far <= FAR_FROM_ORIGIN_M:
        return []
    resolution = float(np.spacing(np.float32(far)))
    return [f"keyframes: the show reaches {far:.4g} m from the origin, where float32 exports (Crazyflie) resolve "
            f"{resolution * 1e3:.3g} mm: consider a local origin"]


def _keyframe_warnings(keyframes: list[Keyframe]) -> list[str]:
    warnings = []
    for j, k in enumerate(keyframes):
        if abs(abs(k.euler_deg[1]) % 180.0 - 90.0) < 90.0 - PITCH_WARNING_DEG:
            warnings.append(
                f"keyframes[{j}].euler_deg: pitch {k.euler_deg[1]:g} deg is near +-90 deg, where Euler "
                "angles need large rates for small rotations"
            )
    return warnings


#: Spec keys of a vehicle that the model stores under another name or unit: key -> (field, conversion).
_VEHICLE_KEYS = {
    "spins": ("rotor_spins", lambda v: np.asarray(v, dtype=float)),
    "max_body_rate_dps": ("max_body_rate_radps", math.radians),
    "max_tilt_deg": ("max_tilt_rad", math.radians),
}
#: Scalar keys stored as floats as they are (their unit is SI already).
_SI_SUFFIXES = ("_kg", "_m", "_n", "_s", "_nspm")
#: The vehicle's motion limits (vrbopt.vehicle.MotionLimits), SI as given.
_MOTION_KEYS = ("max_speed_xy_mps", "max_climb_mps", "max_descent_mps", "max_acceleration_mps2", "ceiling_m")
#: Keys a vehicle without a preset must give.
_VEHICLE_REQUIRED = ["mass_kg", "inertia_kgm2", "arm_length_m", "layout", "spins", "torque_to_thrust_m",
                     "rotor_force_min_n", "rotor_force_max_n", "max_body_rate_dps", "max_tilt_deg"]


def _resolve_vehicle(vs: VehicleSpec, problems: list[str]) -> VehicleModel | None:
    """The vehicle model: a preset with the spec's keys over it, or every key given (SI from here)."""
    given = vs.model_dump(exclude_none=True, exclude={"preset", "gains", *_MOTION_KEYS})
    motion: dict[str, Any] = {k: float(v) for k, v in vs.model_dump(include=set(_MOTION_KEYS), exclude_none=True).items()}
    base = PRESETS[vs.preset] if vs.preset else None
    if base is None:
        missing = [k for k in _VEHICLE_REQUIRED if k not in given]
        for k in missing:
            problems.append(f"vehicle.{k}: missing (give it or name a preset)")
        if missing:
            return None
    f_min = given.get("rotor_force_min_n", base.rotor_force_min_n if base else None)
    f_max = given.get("rotor_force_max_n", base.rotor_force_max_n if base else None)
    if f_max is not None and f_min is not None and f_max <= f_min:
        problems.append(f"vehicle.rotor_force_max_n: {f_max:g} N is not above rotor_force_min_n = {f_min:g} N")
    fields: dict = {}
    for key, value in given.items():
        name, convert = _VEHICLE_KEYS.get(key, (key, float if key.endswith(_SI_SUFFIXES) else None))
        fields[name] = convert(value) if convert else value
    if "inertia_kgm2" in given:
        inertia = _inertia(given["inertia_kgm2"], problems)
        if inertia is None:
            return None
        fields["inertia_kgm2"] = inertia
    if "spins" in given and sorted(given["spins"]) != [-1, -1, 1, 1]:
        problems.append("vehicle.spins: needs two rotors of each spin direction")
        return None
    gains = base.gains if base else ControllerGains()
    if motion:
        fields["motion"] = replace(base.motion if base else MotionLimits(), **motion)
    if vs.gains is not None:
        fields["gains"] = replace(gains, **vs.gains.model_dump(exclude_none=True))
    try:
        vehicle = replace(base, **fields) if base is not None else VehicleModel(name="custom", **fields)
    except np.linalg.LinAlgError:
        vehicle = None
    cond = np.inf if vehicle is None else float(np.linalg.cond(vehicle.mixer))
    if cond > MAX_MIXER_CONDITION:
        problems.append(f"vehicle: the rotor layout (arm_length_m, layout, spins, torque_to_thrust_m) makes the mixer "
                        f"singular (condition number {cond:.3g}): the rotors cannot produce every torque")
        return None
    return vehicle


def _inertia(value, problems: list[str]) -> np.ndarray | None:
    """(3, 3) symmetric positive definite inertia from [Ixx, Iyy, Izz] or a 3x3 matrix, kg m^2."""
    try:
        inertia = np.asarray(value, dtype=float)
    except ValueError:
        inertia = np.zeros(0)
    if inertia.shape not in ((3,), (3, 3)):
        problems.append("vehicle.inertia_kgm2: give [Ixx, Iyy, Izz] or a 3x3 matrix (kg m^2)")
        return None
    inertia = np.diag(inertia) if inertia.shape == (3,) else inertia
    if not np.allclose(inertia, inertia.T) or np.min(np.linalg.eigvalsh(0.5 * (inertia + inertia.T))) <= 0:
        problems.append("vehicle.inertia_kgm2: must be symmetric positive definite")
        return None
    return inertia


def _resolve_sequence(spec: ShowSpec, times: np.ndarray, formations: dict, problems: list[str]) -> list[Phase]:
    phases = []
    t = float(times[0])
    current = None
    for i, step in enumerate(spec.sequence):
        kind = "hold" if step.hold is not None else "transition"
        fname = step.hold if step.hold is not None else step.transition
        if fname not in formations:
            problems.append(f"sequence[{i}].{kind}: unknown formation {fname!r}")
        if i == 0 and kind != "hold":
            problems.append("sequence[0]: the show must start with a hold (it names the first formation)")
        if kind == "hold" and current is not None and fname != current:
            problems.append(
                f"sequence[{i}].hold: formation {fname!r} follows {current!r} without a transition"
            )
        method = (step.method or spec.transitions.default_method) if kind == "transition" else None
        assignment: str | tuple[int, ...] | None = None
        if kind == "transition":
            asked = step.assignment or "optimal"
            if isinstance(asked, list):
                n = len(spec.team)
                if sorted(asked) != list(range(n)):
                    problems.append(f"sequence[{i}].assignment: {asked} is not a permutation of the slots "
                                    f"0..{n - 1} (one slot per vehicle, in team order)")
                assignment = tuple(asked)
            else:
                assignment = asked
        phases.append(Phase("hold" if kind == "hold" else "transition", fname or "", t, t + step.duration_s, method,
                            assignment))
        t += step.duration_s
        current = fname
    span = float(times[-1] - times[0])
    total = t - float(times[0])
    if abs(total - span) > 1e-9 * max(1.0, span):
        problems.append(
            f"sequence: durations add up to {total:g} s, the keyframes span {span:g} s "
            f"(from {times[0]:g} s to {times[-1]:g} s)"
        )
    elif phases:
        last = phases[-1]
        phases[-1] = replace(last, end_s=float(times[-1]))
    return phases
