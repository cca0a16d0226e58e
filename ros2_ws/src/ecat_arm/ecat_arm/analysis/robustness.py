"""A robustness study's draws and report: how a controller fares over the plant's uncertainty.

A study varies parameters of the run with ``--vary TARGETS=DIST``:

- ``TARGETS``: one ``NODE.PARAM`` or several, comma-separated, that take the same draw (a
  friction level and its static level, so that ``F_s >= F_c`` still holds);
- ``DIST``: ``uniform:a:b``, ``loguniform:a:b`` (0 < a < b), ``normal:mu:sigma`` (sigma >= 0),
  ``choice:v1,v2,...``; ``factor:DIST`` multiplies each target's value in the run (its default,
  the config's or the experiment's) by the draw: ``factor:uniform:0.7:1.3`` is ±30 %.

Sample i of a study with seed s draws from ``numpy.random.default_rng([s, i])``, every
``--vary`` in the order given, so a sample does not depend on how many there are: a study
extended or resumed draws the same samples. The report (:func:`report`) holds the yield (the
fraction of samples that meet every target; a metric that could not be computed misses), a
histogram of each metric, and the worst sample with the one ``ecat-arm run`` command that
reproduces it.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

_KINDS = ('uniform', 'loguniform', 'normal', 'choice')
_TARGET = re.compile(r'^([a-z_]+\.[a-z0-9_]+)\s*(<=|>=)\s*(\S+)$')


@dataclass(frozen=True)
class Variation:
    """One ``--vary``: its targets and how a draw is made."""

    targets: tuple[str, ...]
    kind: str
    args: tuple[float, ...] = ()
    choices: tuple[str, ...] = ()
    factor: bool = False

    def draw(self, rng: np.random.Generator) -> float | str:
        if self.kind == 'choice':
            return self.choices[int(rng.integers(len(self.choices)))]
        a, b = self.args
        if self.kind == 'uniform':
            return float(rng.uniform(a, b))
        if self.kind == 'loguniform':
            return float(math.exp(rng.uniform(math.log(a), math.log(b))))
        return float(rng.normal(a, b))


def parse_variation(text: str) -> Variation:
    """``TARGETS=DIST`` (module docstring); ValueError with the reason."""
    targets_text, sep, dist = text.partition('=')
    targets = tuple(t.strip() for t in targets_text.split(',') if t.strip())
    if not sep or not targets or not dist:
        raise ValueError(f'--vary {text!r}: expected NODE.PARAM[,NODE.PARAM...]=DIST')
    for target in targets:
        node, dot, param = target.partition('.')
        if not dot or not node or not param:
            raise ValueError(f'--vary {text!r}: {target!r} is not NODE.PARAM')
    factor = dist.startswith('factor:')
    if factor:
        dist = dist[len('factor:'):]
    kind, _, rest = dist.partition(':')
    if kind not in _KINDS:
        raise ValueError(f'--vary {text!r}: unknown distribution {kind!r} '
                         f'(one of {", ".join(_KINDS)}, optionally after factor:)')
    if kind == 'choice':
        choices = tuple(c.strip() for c in rest.split(',') if c.strip())
        if not choices:
            raise ValueError(f'--vary {text!r}: choice needs at least one value')
        if factor:
            try:
                [float(c) for c in choices]
            except ValueError:
                raise ValueError(f'--vary {text!r}: a factor must be a number') from None
        return Variation(targets, kind, choices=choices, factor=factor)
    parts = rest.split(':')
    try:
        args = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f'--vary {text!r}: {kind} wants two numbers, got {rest!r}') from None
    if len(args) != 2 or not all(math.isfinite(a) for a in args):
        raise ValueError(f'--vary {text!r}: {kind} wants two finite numbers, got {rest!r}')
    a, b = args
    if kind in ('uniform', 'loguniform') and not a < b:
        raise ValueError(f'--vary {text!r}: {kind} needs a < b')
    if kind == 'loguniform' and not a > 0:
        raise ValueError(f'--vary {text!r}: loguniform needs 0 < a')
    if kind == 'normal' and b < 0:
        raise ValueError(f'--vary {text!r}: normal needs sigma >= 0')
    return Variation(targets, kind, args=args, factor=factor)


def sample(variations: Sequence[Variation], seed: int, index: int,
           base: Mapping[str, Any]) -> list[str]:
    """The NODE.PARAM=VALUE overrides of sample ``index`` (module docstring); ``base`` holds
    each factor target's value in the run (by NODE.PARAM)."""
    rng = np.random.default_rng([seed, index])
    sets = []
    for v in variations:
        value = v.draw(rng)
        for target in v.targets:
            if v.factor:
                sets.append(f'{target}={float(base[target]) * float(value)!r}')
            else:
                sets.append(f'{target}={value!r}' if isinstance(value, float)
                            else f'{target}={value}')
    return sets


@dataclass(frozen=True)
class Target:
    """``metric <= limit`` (or ``>=``) for a sample to count in the yield."""

    metric: str
    at_least: bool
    limit: float

    def met(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        return value >= self.limit if self.at_least else value <= self.limit

    def __str__(self) -> str:
        return f'{self.metric} {">=" if self.at_least else "<="} {self.limit:g}'


def parse_target(text: str) -> Target:
    match = _TARGET.match(text.strip())
    if match is None:
        raise ValueError(f'--target {text!r}: expected SECTION.METRIC<=VALUE or >=VALUE')
    try:
        limit = float(match.group(3))
    except ValueError:
        raise ValueError(f'--target {text!r}: {match.group(3)!r} is not a number') from None
    return Target(match.group(1), match.group(2) == '>=', limit)


def default_targets(kind: str) -> list[Target]:
    """PD-ADRC's targets of the bench that do not depend on the environment (its e_ss and
    friction reduction for steps, its contact force for polishing)."""
    from ecat_arm.analysis.bench.targets import TARGETS
    picked = {('table1', 'rigid', 'ess_nm'), ('table1', 'rigid', 'friction_reduction_pct'),
              ('table2', 'polishing', 'fz_mean_n'), ('table2', 'polishing', 'fz_max_n')}
    section = {'torque_step': 'table1', 'polishing': 'table2'}.get(kind)
    metric_section = {'table1': 'step', 'table2': 'polishing'}
    return [Target(f'{metric_section[t.bench]}.{t.metric}', t.at_least, t.limit)
            for t in TARGETS if t.bench == section and (t.bench, t.key, t.metric) in picked]


def study_yield(rows: Sequence[Mapping[str, Any]], targets: Sequence[Target]) -> float:
    """The fraction of the rows that meet every target (NaN with no rows or no targets)."""
    if not rows or not targets:
        return math.nan
    return sum(all(t.met(_float(r.get(t.metric))) for t in targets) for r in rows) / len(rows)


def worst(rows: Sequence[Mapping[str, Any]], objective: str) -> Mapping[str, Any] | None:
    """The row with the largest objective (lower is better; a metric that could not be
    computed is worse than any)."""
    if not rows:
        return None
    return max(rows, key=lambda r: (not math.isfinite(_float(r.get(objective))),
                                    _float(r.get(objective)) if math.isfinite(
                                        _float(r.get(objective))) else 0.0))


def _float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def histograms(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str], targets:
               Sequence[Target], out: Path) -> list[str]:
    """One PNG histogram per metric with finite values (the targets drawn); their names."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    names = []
    for metric in metrics:
        values = np.array([_float(r.get(metric)) for r in rows])
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            continue
        fig, ax = plt.subplots(figsize=(5, 3))
        ax.hist(finite, bins=min(30, max(5, finite.size // 5)))
        for t in targets:
            if t.metric == metric:
                ax.axvline(t.limit, color='k', ls='--', lw=1, label=str(t))
        ax.set_xlabel(metric)
        ax.set_ylabel('samples')
        missing = values.size - finite.size
        ax.set_title(f'{finite.size} samples' + (f' ({missing} not computed)' if missing
                                                  else ''))
        if any(t.metric == metric for t in targets):
            ax.legend(fontsize=8)
        fig.tight_layout()
        name = f'hist_{metric.replace(".", "_")}.png'
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        names.append(name)
    return names


def reproduce_command(experiment: str, controller: str | None, duration: float | None,
                      row: Mapping[str, Any], fixed: Sequence[str],
                      varied: Sequence[str]) -> str:
    """The ``ecat-arm run`` command that makes the run of ``row`` again (the graph and
    ``--inprocess`` give the same bag)."""
    parts = ['ecat-arm', 'run', experiment]
    if controller:
        parts += ['--controller', controller]
    if duration is not None:
        parts += ['--duration', f'{duration:g}']
    parts += ['--seed', str(row['seed'])]
    for s in [*fixed, *(f'{name}={row[name]}' for name in varied)]:
        parts += ['--set', s]
    return ' '.join(parts)
