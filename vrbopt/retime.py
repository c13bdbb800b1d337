"""Retiming: the smallest change of a show's durations that makes every check pass.

A spec's timeline is cut at its *events*: the keyframe times and the phase boundaries. Retiming
gives each segment between consecutive events a factor (its new length over its old) and moves
every event accordingly, a piecewise-linear time warp that keeps the order of keyframes and phases
and where each formation change falls on the VRB's path. A keyframe's given derivatives scale with
the warp (order k divided by s^k, s the geometric mean of its two segments' factors), so a stretched
segment is the same motion, slower.

Pinned keyframes (``pin: true``) keep their times, and so does the show's start. Between two pins
the total is fixed: what one segment gains the others of that stretch give back, shrinking alike.
After the last pin the show may grow or shrink.

The search works on certified verdicts: every trial is a full solve (transitions, checks on the
grid, clearance and limits certified between samples) and the result written is the trial that
passed, so it is certified like any solve.

- ``retime``: segments where something fails (the segments a violation's episode overlaps, a
  failed or stalled transition's) share a factor, raised until the show passes and then bisected
  to :data:`STRETCH_TOL`; clusters of such segments apart in time are then lowered one by one.
- ``fastest``: after that, every other segment after the last pin shares one factor, bisected down
  as far as the show still passes (shrinking below 1 where the show has slack); where those are at
  most :data:`REFINE_SEGMENTS`, each of them (those stretched before too) is then lowered on its
  own as far as the show passes, in order (one pass of coordinate descent).
- A transition that failed or stalled is also retimed alone, by its own method's outcome: the
  shortest duration at which it succeeds.

A bisection finds the boundary of a verdict that changes once along the factor; the search does not
prove that a smaller factor cannot pass elsewhere, and says how many trials it made.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .checks import limit_scales
from .errors import SpecError
from .executor import Serial
from .pipeline import ShowResult, phase_walk, plan_transition, solve_show, solve_vrb
from .progress import progress
from .spec import Show, parse_show, parse_text
from .transitions import OutcomeKind

#: Most a segment is stretched (x its old length) before the search gives up.
MAX_STRETCH = 10.0
#: Least factor of a segment (shrinking, with --fastest or to make room between pins).
MIN_FACTOR = 0.1
#: The search stops when the passing factor is within this fraction of the failing one.
STRETCH_TOL = 0.005
#: Times are written to this resolution (s); derivatives to 9 significant digits.
TIME_RESOLUTION_S = 1e-6
#: The secant step after a bisection aims this share short of the margin's zero (on the safe side).
SECANT_BACKOFF = 0.02
#: Factor by which a failing stretch is raised before the bisection.
RAISE = 1.5
#: With --fastest, up to this many segments after the last pin are then lowered one at a time
#: (a bisection each; past it they keep the shared factor), each first by this factor.
REFINE_SEGMENTS, LOWER = 12, 0.85
#: A keyframe's derivatives: spec key -> order.
DERIVATIVES = {"velocity": 1, "acceleration": 2, "jerk": 3, "snap": 4}


@dataclass(frozen=True)
class Timeline:
    """The events of a spec: ``t`` (M+1,) times, s, in order; ``pinned`` (M+1,) bool; the event of
    every keyframe ``keyframe`` (K,) and of every phase boundary ``boundary`` (P+1,)."""

    t: np.ndarray
    pinned: np.ndarray
    keyframe: np.ndarray
    boundary: np.ndarray

    @staticmethod
    def of(data: dict) -> Timeline:
        """The timeline of valid spec data (as :func:`vrbopt.spec.parse_show` accepts it)."""
        kt = np.array([float(k["t_s"]) for k in data["keyframes"]])
        bounds = kt[0] + np.concatenate([[0.0], np.cumsum([float(s["duration_s"]) for s in data["sequence"]])])
        bounds[-1] = kt[-1]  # the spec's own rule: the durations end at the last keyframe
        both = np.concatenate([kt, bounds])
        order = np.argsort(both, kind="stable")
        # times within the spec's tolerance are one event
        new = np.concatenate([[True], np.diff(both[order]) > 1e-9 * np.maximum(1.0, np.abs(both[order][1:]))])
        event = np.empty(both.size, dtype=int)
        event[order] = np.cumsum(new) - 1
        t = both[order][new]
        pinned = np.zeros(t.size, dtype=bool)
        pinned[0] = True
        for k, frame in enumerate(data["keyframes"]):
            if frame.get("pin"):
                pinned[event[k]] = True
        return Timeline(t, pinned, event[: kt.size], event[kt.size:])

    @property
    def lengths(self) -> np.ndarray:
        """(M,) the segments' lengths, s."""
        return np.diff(self.t)

    def stretch_of(self, segment: int) -> tuple[int, int]:
        """The segments [a, b) between the pins around ``segment`` (b = M after the last pin)."""
        pins = np.flatnonzero(self.pinned)
        a = int(pins[pins <= segment].max())
        after = pins[pins > segment]
        return a, int(after.min()) if after.size else self.t.size - 1

    def layout(self, chosen: dict[int, float], free: float = 1.0) -> np.ndarray | None:
        """(M,) factors: ``chosen`` segments at theirs; between two pins the others shrink or grow
        alike to keep the pins' times; after the last pin the others take ``free``. None when
        that leaves a segment below :data:`MIN_FACTOR` (no room between the pins)."""
        f = np.ones(self.t.size - 1)
        lengths = self.lengths
        for j, x in chosen.items():
            f[j] = x
        for a, b in {self.stretch_of(j) for j in range(f.size)}:
            rest = [j for j in range(a, b) if j not in chosen]
            if b == f.size and not self.pinned[-1]:
                f[rest] = free
                continue
            if not any(j in chosen for j in range(a, b)):
                continue
            room = lengths[a:b].sum() - sum(f[j] * lengths[j] for j in range(a, b) if j in chosen)
            left = sum(lengths[j] for j in rest)
            if left <= 0 or room / left < MIN_FACTOR:
                return None
            f[rest] = room / left
        return f

    def warp(self, factors: np.ndarray) -> np.ndarray:
        """(M+1,) the events' new times: pins stay, every other event moves by what the segments
        since the last pin gained (to :data:`TIME_RESOLUTION_S`; an event that does not move keeps
        its exact time)."""
        gain = (factors - 1.0) * self.lengths
        out = self.t.copy()
        acc = 0.0
        for e in range(1, self.t.size):
            acc = 0.0 if self.pinned[e] else acc + gain[e - 1]
            if acc != 0.0:
                out[e] = round((self.t[e] + acc) / TIME_RESOLUTION_S) * TIME_RESOLUTION_S
        return out

    def segments_in(self, times: np.ndarray, start_s: float, end_s: float) -> set[int]:
        """The segments of the timeline ``times`` (M+1,) that [start_s, end_s] overlaps."""
        return {j for j in range(times.size - 1) if times[j] <= end_s and times[j + 1] >= start_s}


def _time(x: float) -> str:
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def changes(data: dict, line: Timeline, factors: np.ndarray) -> dict[tuple, str]:
    """The spec fields a timing changes, as path -> new text: keyframe times, phase durations and
    the keyframes' derivatives (only those that differ from the spec)."""
    new = line.warp(factors)
    out: dict[tuple, str] = {}
    for k, frame in enumerate(data["keyframes"]):
        e = int(line.keyframe[k])
        if new[e] != line.t[e]:
            out[("keyframes", k, "t_s")] = _time(new[e])
        around = [factors[j] for j in (e - 1, e) if 0 <= j < factors.size]
        s = math.exp(sum(math.log(x) for x in around) / len(around))
        if s == 1.0:
            continue
        for key, order in DERIVATIVES.items():
            for axis, value in (frame.get(key) or {}).items():
                if value is not None and value != 0:
                    out[("keyframes", k, key, axis)] = f"{float(value) / s ** order:.9g}"
    for i in range(len(data["sequence"])):
        a, b = int(line.boundary[i]), int(line.boundary[i + 1])
        if new[a] != line.t[a] or new[b] != line.t[b]:
            out[("sequence", i, "duration_s")] = _time(new[b] - new[a])
    return out


def rewrite(text: str, edits: dict[tuple, str]) -> str:
    """``text`` with the scalars at the paths of ``edits`` replaced, everything else (comments,
    layout, the other numbers) as it was."""
    if not edits:
        return text
    root = yaml.compose(text, Loader=yaml.SafeLoader)
    spans = []
    for path, value in edits.items():
        node = root
        for key in path:
            if isinstance(node, yaml.SequenceNode):
                node = node.value[key]
            else:
                node = next(v for k, v in node.value if k.value == key)
        spans.append((node.start_mark.index, node.end_mark.index, value))
    for a, b, value in sorted(spans, reverse=True):
        text = text[:a] + value + text[b:]
    return text


@dataclass(frozen=True, eq=False)
class Trial:
    """One timing tried: its factors (M,), the retimed spec's text and show, and the solve."""

    factors: np.ndarray
    text: str
    show: Show
    result: ShowResult

    @property
    def passed(self) -> bool:
        return self.result.diagnostics.passed


@dataclass(frozen=True)
class Binding:
    """The limit nearest to breaking in a result: its quantity, certified margin (in its units)
    and that margin as a fraction of the limit's scale."""

    quantity: str
    margin: float
    fraction: float


def binding(result: ShowResult) -> Binding:
    """The certified limit (or the clearance) with the least margin relative to its scale."""
    d = result.diagnostics
    scales = limit_scales(result.show.vehicle)
    options = [Binding(q, m.margin, m.margin / scales.get(q, 1.0)) for q, m in d.extremes.items()
               if np.isfinite(m.margin) and q in scales]
    if result.show.n_vehicles > 1 and d.clearance.limit_m > 0:
        options.append(Binding("separation_m", d.clearance.margin_m, d.clearance.margin_m / d.clearance.limit_m))
    return min(options, key=lambda b: b.fraction)


@dataclass(frozen=True)
class TransitionTiming:
    """A transition that failed or stalled as specified, and the shortest duration (s) at which
    its method succeeds (None: not within :data:`MAX_STRETCH`)."""

    phase: int
    method: str
    outcome: str
    duration_s: float
    shortest_s: float | None


@dataclass(frozen=True, eq=False)
class Retiming:
    """The outcome of a search: the spec as given and the trial chosen (the passing one, or the
    last tried when none passed), the factors per segment, the trials made, and the failed
    transitions' shortest durations."""

    line: Timeline
    original: Trial
    chosen: Trial
    trials: int
    transitions: list[TransitionTiming] = field(default_factory=list)
    reason: str = ""  # why no timing passes (empty when one does)

    @property
    def passed(self) -> bool:
        return self.chosen.passed

    @property
    def new_times(self) -> np.ndarray:
        return self.line.warp(self.chosen.factors)


class Search:
    """Trials of one spec: ``prepare`` turns each retimed show into what is solved (the command
    line's rate options), ``executor`` runs each solve's parallel work."""

    def __init__(self, text: str, where: str, prepare: Callable[[Show], Show] = lambda s: s,
                 executor: Serial | None = None):
        self.text, self.where, self.prepare, self.executor = text, where, prepare, executor
        self.data = parse_text(text, where)
        parse_show(self.data)  # a spec with problems is refused here, each named (SpecError)
        self.line = Timeline.of(self.data)
        self.count = 0
        self.bar = progress(total=None, desc="retime: solves")  # on a terminal only

    def spec(self, factors: np.ndarray) -> tuple[str, Show]:
        """The retimed spec's text and show."""
        text = rewrite(self.text, changes(self.data, self.line, factors))
        try:
            show = parse_show(parse_text(text, self.where))
        except SpecError as exc:  # e.g. a phase now too short for the output rate
            raise SpecError([f"{self.where} retimed by {np.round(factors, 4).tolist()}: {p}" for p in exc.problems]) from None
        return text, self.prepare(show)

    def trial(self, factors: np.ndarray) -> Trial:
        text, show = self.spec(factors)
        self.count += 1
        trial = Trial(factors, text, show, solve_show(show, executor=self.executor))
        self.bar.update(1)
        self.bar.set_postfix_str(f"{show.keyframe_times_s[-1] - show.keyframe_times_s[0]:.6g} s "
                                 f"{'passes' if trial.passed else 'fails'}")
        return trial

    def culprits(self, trial: Trial) -> set[int]:
        """The segments where ``trial`` fails: those its violations' episodes overlap, and those of
        its failed or stalled transitions."""
        times = self.line.warp(trial.factors)
        d = trial.result.diagnostics
        out: set[int] = set()
        for v in d.all_violations:
            out |= self.line.segments_in(times, min(v.start_s, v.time_s), max(v.end_s, v.time_s))
        for i in d.failed_transitions:
            out |= set(range(int(self.line.boundary[i]), int(self.line.boundary[i + 1])))
        return out


def _clusters(segments: set[int]) -> list[list[int]]:
    """Runs of consecutive segment indices."""
    runs: list[list[int]] = []
    for j in sorted(segments):
        if runs and runs[-1][-1] == j - 1:
            runs[-1].append(j)
        else:
            runs.append([j])
    return runs


def _bisect(passes: Callable[[float], bool], fail: float, ok: float,
            fraction: Callable[[], float | None] | None = None) -> float:
    """Narrow [fail, ok] (either order) to :data:`STRETCH_TOL` on the ratio; returns the passing end.

    With ``fraction`` (the binding margin of the latest trial, as a fraction of its limit's scale,
    negative when broken) the two ends are then joined by a secant in log x, and the point where
    the margin crosses zero is tried: one more trial, kept if it passes."""
    seen: dict[float, float] = {}

    def test(x: float) -> bool:
        result = passes(x)
        if fraction is not None and (f := fraction()) is not None:  # None: no trial was made at x
            seen[x] = f
        return result

    while max(fail, ok) / min(fail, ok) - 1.0 > STRETCH_TOL:
        mid = math.sqrt(fail * ok)
        if test(mid):
            ok = mid
        else:
            fail = mid
    f_ok, f_fail = seen.get(ok), seen.get(fail)
    if f_ok is not None and f_fail is not None and f_fail < 0.0 < f_ok:
        u = f_ok / (f_ok - f_fail)  # the zero of the margin, linear in log x between the ends
        x = ok * (fail / ok) ** (u * (1.0 - SECANT_BACKOFF))
        if x != ok and test(x):
            ok = x
    return ok


def retime(search: Search, fastest: bool = False) -> Retiming:
    """The smallest stretch that passes (and with ``fastest`` the shortest show), see the module."""
    try:
        return _retime(search, fastest)
    finally:
        search.bar.close()


def _retime(search: Search, fastest: bool) -> Retiming:
    line = search.line
    size = line.t.size - 1
    original = search.trial(np.ones(size))
    last = passing = original  # the latest trial, and the latest that passed (the bisections end on it)

    fresh = False  # whether the latest attempt made a trial (``last``)

    def attempt(factors: np.ndarray | None) -> bool:
        nonlocal last, passing, fresh
        fresh = False
        if factors is None:  # no room between the pins
            return False
        try:
            last = search.trial(factors)
        except SpecError:  # e.g. a phase shrunk below one output sample: not a timing to take
            return False
        fresh = True
        if last.passed:
            passing = last
        return last.passed

    def margin() -> float | None:
        return binding(last.result).fraction if fresh else None

    def give_up(reason: str) -> Retiming:
        return Retiming(line, original, last, search.count, _transitions(search, original), reason)

    chosen: dict[int, float] = {}
    if not original.passed:
        culprit = search.culprits(original)
        fail, x = 1.0, RAISE
        while True:
            factors = line.layout({j: x for j in culprit})
            if factors is None:
                return give_up(f"stretching the failing segments {x:.3g}x leaves no room between the pins")
            if attempt(factors):
                break
            if grown := search.culprits(last) - culprit:  # now it fails elsewhere too: stretch those alike
                culprit |= grown
                fail = 1.0  # what failed before was a narrower stretch; only the spec as given is known to fail
                continue
            if x >= MAX_STRETCH:
                return give_up(f"no stretch up to {MAX_STRETCH:g}x passes")
            fail, x = x, min(x * RAISE, MAX_STRETCH)
        x = _bisect(lambda y: attempt(line.layout({j: y for j in culprit})), fail, x, margin)
        chosen = {j: x for j in culprit}
        clusters = _clusters(culprit)
        if len(clusters) > 1:  # each place that failed on its own stretch
            for run in clusters:
                def lowered(y: float, run=run) -> bool:
                    return attempt(line.layout({**chosen, **{j: y for j in run}}))

                y = 1.0 if lowered(1.0) else _bisect(lowered, 1.0, chosen[run[0]], margin)
                chosen.update({j: y for j in run})
    tail = [j for j in range(size) if line.stretch_of(j)[1] == size] if not line.pinned[-1] else []
    if fastest and tail:
        def shrunk(y: float) -> bool:
            return attempt(line.layout(chosen, free=y))

        if any(j not in chosen for j in tail):
            y = MIN_FACTOR if shrunk(MIN_FACTOR) else _bisect(shrunk, MIN_FACTOR, 1.0, margin)
            chosen.update({j: y for j in tail if j not in chosen})
        if len(tail) <= REFINE_SEGMENTS:  # then each on its own (the stretched too), as far as it passes
            for j in tail:
                def alone(x: float, j=j) -> bool:
                    return attempt(line.layout({**chosen, j: x}))

                x, fail = chosen[j], chosen[j] * LOWER
                while x > MIN_FACTOR and alone(fail):
                    x, fail = fail, max(MIN_FACTOR, fail * LOWER)
                if x > MIN_FACTOR and fail < x:
                    x = _bisect(alone, fail, x, margin)
                chosen[j] = x
    return Retiming(line, original, passing, search.count, _transitions(search, original))


def _transitions(search: Search, original: Trial) -> list[TransitionTiming]:
    """Every transition that failed or stalled as specified, with the shortest duration at which
    its method succeeds (its segments stretched alone, the others as given; the VRB and that
    transition planned, not the whole show)."""
    out = []
    line = search.line
    for i, (method, outcome) in original.result.diagnostics.failed_transitions.items():
        segments = range(int(line.boundary[i]), int(line.boundary[i + 1]))

        def succeeds(x: float, i=i, segments=segments) -> bool:
            factors = line.layout({j: x for j in segments})
            if factors is None:
                return False
            _, show = search.spec(factors)
            vrb, _ = solve_vrb(show)
            step = list(phase_walk(show))[i]
            search.count += 1
            return plan_transition(show, vrb, step, step.phase.method).outcome.kind not in (OutcomeKind.FAILED,
                                                                                           OutcomeKind.STALLED)

        fail, x, shortest = 1.0, RAISE, None
        while True:
            if succeeds(x):
                factors = line.layout({j: _bisect(succeeds, fail, x) for j in segments})
                assert factors is not None  # it passed there
                new = line.warp(factors)
                shortest = float(new[line.boundary[i + 1]] - new[line.boundary[i]])
                break
            if x >= MAX_STRETCH:
                break
            fail, x = x, min(x * RAISE, MAX_STRETCH)
        phase = original.show.phases[i]
        out.append(TransitionTiming(i, method, str(outcome), phase.end_s - phase.start_s, shortest))
    return out


def table_rows(data: dict, retiming: Retiming) -> list[tuple[str, str, str, str]]:
    """(field, old, new, factor) for every keyframe time and phase duration, in spec order."""
    line, new = retiming.line, retiming.new_times
    rows = []
    for k in range(len(data["keyframes"])):
        e = int(line.keyframe[k])
        rows.append((f"keyframes[{k}].t_s", _time(line.t[e]), _time(new[e]), "pinned" if line.pinned[e] and k else ""))
    for i in range(len(data["sequence"])):
        a, b = int(line.boundary[i]), int(line.boundary[i + 1])
        old, now = line.t[b] - line.t[a], new[b] - new[a]
        rows.append((f"sequence[{i}].duration_s", _time(old), _time(now), f"{now / old:.6g}"))
    return rows


def retime_dict(retiming: Retiming, fastest: bool) -> dict:
    """retime.json: the search, the factors per segment and the verdict."""
    line, new = retiming.line, retiming.new_times
    b = binding(retiming.chosen.result)
    return {
        "passed": retiming.passed, "fastest": fastest, "trials": retiming.trials, "reason": retiming.reason,
        "duration_s": {"old": float(line.t[-1] - line.t[0]), "new": float(new[-1] - new[0])},
        "binding": {"quantity": b.quantity, "margin": b.margin, "fraction_of_scale": b.fraction},
        "settings": {"max_stretch": MAX_STRETCH, "min_factor": MIN_FACTOR, "stretch_tolerance": STRETCH_TOL,
                     "time_resolution_s": TIME_RESOLUTION_S},
        "segments": [{"start_s": float(line.t[j]), "end_s": float(line.t[j + 1]), "new_start_s": float(new[j]),
                      "new_end_s": float(new[j + 1]), "factor": float(retiming.chosen.factors[j]),
                      "pinned_start": bool(line.pinned[j])} for j in range(line.t.size - 1)],
        "failed_transitions": [{"phase": t.phase, "method": t.method, "outcome": t.outcome,
                                "duration_s": t.duration_s, "shortest_s": t.shortest_s} for t in retiming.transitions],
    }


def retime_summary(retiming: Retiming, fastest: bool) -> list[str]:
    """The first lines of ``vrbopt retime``: what was found, the binding limit, the transitions."""
    name = retiming.chosen.show.name
    line, new = retiming.line, retiming.new_times
    old_s, new_s = line.t[-1] - line.t[0], new[-1] - new[0]
    f = retiming.chosen.factors
    changed = int(np.sum(f != 1.0))
    b = binding(retiming.chosen.result)
    what = "the fastest timing that passes" if fastest else "the smallest stretch that passes"
    if retiming.passed:
        lines = [f"RETIMED: {name}: {what}: {_time(old_s)} s -> {_time(new_s)} s, {changed} of {f.size} segments "
                 f"changed (factors {f.min():.4g} to {f.max():.4g}), {retiming.trials} solves"]
    else:
        broken = sorted({v.quantity for v in retiming.chosen.result.diagnostics.all_violations})
        lines = [f"RETIME FAILED: {name}: {retiming.reason}; the last tried ({_time(new_s)} s) still fails: "
                 f"{', '.join(broken) or 'transitions'}"]
    lines.append(f"{'binding' if retiming.passed else 'worst'}: {b.quantity}, certified margin {b.margin:.4g} "
                 f"({100 * b.fraction:.3g} % of its scale)")
    for t in retiming.transitions:
        shortest = (f"succeeds from {_time(t.shortest_s)} s" if t.shortest_s is not None
                    else f"does not succeed within {MAX_STRETCH:g}x")
        lines.append(f"transition {t.phase} ({t.method}) {t.outcome.split(':')[0]} at {_time(t.duration_s)} s; "
                     f"its method {shortest}")
    return lines


def spec_name(path: str | Path) -> str:
    """The retimed spec's file name in the result folder."""
    return "retimed" + (Path(path).suffix or ".yaml")
