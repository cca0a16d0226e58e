"""The one config loader: ROS parameter files, experiment definitions and ``--set`` overrides.

A node's parameters resolve in this order, later wins:

1. the defaults in the node's :class:`~ecat_arm_core.parameters.ParamSpec` table;
2. ``config/*.yaml`` — ROS parameter files (``node_name: ros__parameters: {...}``), one per
   concern (hardware, servos, impedance, reference, recorder);
3. the experiment (``config/experiments/NAME.yaml``): its ``parameters:`` section has the same
   ``node: ros__parameters:`` form, its ``experiment:`` section names the graph and the run;
4. the command line: ``--controller``, ``--duration``, ``--seed`` and ``--set NODE.PARAM=VALUE``.

Every value is checked against its spec; an unknown node, an unknown parameter or a bad value
raises :class:`ConfigError` with one line that names the file (or ``--set``) and the problem.
A servo parameter under its old flat name (``kp``) is refused with its name now
(``pd_adrc.kp``, :data:`ecat_arm_core.control.registry.RENAMED`).
"""
from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ecat_arm_core.control.registry import RENAMED
from ecat_arm_core.parameters import ParamSpec, Value, flatten, spec_table, validate

SpecsFor = Callable[[str], Sequence[ParamSpec] | None]

EXPERIMENT_KEYS = {'name', 'kind', 'description', 'duration', 'seed', 'nodes', 'controller',
                   'joint', 'info'}
EXPERIMENT_KINDS = ('torque_step', 'harmonic', 'polishing', 'free')
_NODE_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


class ConfigError(ValueError):
    """A configuration problem, reported as one line (exit code 2 at the command line)."""


def config_dir() -> Path:
    """Where the configuration lives: ``$ECAT_ARM_CONFIG``, else the source checkout's
    ``config/`` (editable install), else the installed ``share/ecat_arm/config``."""
    env = os.environ.get('ECAT_ARM_CONFIG')
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[4] / 'config'
    if (checkout / 'experiments').is_dir():
        return checkout
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    for prefix in prefixes:
        candidate = Path(prefix) / 'share' / 'ecat_arm' / 'config'
        if prefix and (candidate / 'experiments').is_dir():
            return candidate
    raise ConfigError('cannot find the ecat_arm config directory (set ECAT_ARM_CONFIG)')


def load_yaml(path: Path) -> Any:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read: {exc.strerror or exc}') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigError(f'{path}:{where}: malformed YAML: {problem}') from None


def parse_param_tree(tree: Any, where: str) -> dict[str, dict[str, object]]:
    """``{node: {ros__parameters: {...}}}`` → ``{node: {dotted.name: value}}``."""
    if tree is None:
        return {}
    if not isinstance(tree, Mapping):
        raise ConfigError(f'{where}: expected a mapping of node names')
    out: dict[str, dict[str, object]] = {}
    for node, body in tree.items():
        node = str(node).lstrip('/')
        if not _NODE_NAME.match(node):
            raise ConfigError(f'{where}: {node!r} is not a node name')
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
            raise ConfigError(f'{where}: {node}: expected exactly one key, ros__parameters')
        params = body['ros__parameters'] or {}
        if not isinstance(params, Mapping):
            raise ConfigError(f'{where}: {node}: ros__parameters must be a mapping')
        out[node] = flatten(params)
    return out


def load_param_file(path: Path) -> dict[str, dict[str, object]]:
    return parse_param_tree(load_yaml(path), str(path))


@dataclass
class Experiment:
    """An experiment definition: the graph (node names), the run and per-node overrides."""

    name: str
    kind: str
    description: str
    duration: float
    seed: int
    nodes: list[str]
    controller: str | None
    joint: str | None
    info: dict[str, object]
    parameters: dict[str, dict[str, object]]
    source: Path | None = None
    definition: dict[str, object] = field(default_factory=dict)


def find_experiment(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        if not path.is_file():
            raise ConfigError(f'{name_or_path}: no such experiment file')
        return path
    candidate = config_dir() / 'experiments' / f'{name_or_path}.yaml'
    if not candidate.is_file():
        known = ', '.join(list_experiments()) or 'none'
        raise ConfigError(f'unknown experiment {name_or_path!r} (known: {known})')
    return candidate


def list_experiments() -> list[str]:
    try:
        return sorted(p.stem for p in (config_dir() / 'experiments').glob('*.yaml'))
    except ConfigError:
        return []


def load_experiment(name_or_path: str) -> Experiment:
    path = find_experiment(name_or_path)
    tree = load_yaml(path)
    where = str(path)
    if not isinstance(tree, Mapping) or 'experiment' not in tree:
        raise ConfigError(f'{where}: expected an "experiment:" section')
    unknown = set(tree) - {'experiment', 'parameters'}
    if unknown:
        raise ConfigError(f'{where}: unknown top-level key {sorted(unknown)[0]!r}')
    head = tree['experiment']
    if not isinstance(head, Mapping):
        raise ConfigError(f'{where}: experiment: must be a mapping')
    bad = set(head) - EXPERIMENT_KEYS
    if bad:
        raise ConfigError(f'{where}: experiment: unknown key {sorted(bad)[0]!r}')
    kind = head.get('kind', 'free')
    if kind not in EXPERIMENT_KINDS:
        raise ConfigError(f'{where}: experiment.kind must be one of {", ".join(EXPERIMENT_KINDS)}')
    nodes = head.get('nodes')
    if not isinstance(nodes, list) or not nodes or not all(isinstance(n, str) for n in nodes):
        raise ConfigError(f'{where}: experiment.nodes must be a non-empty list of node names')
    if 'hardware' not in nodes:
        raise ConfigError(f'{where}: experiment.nodes must include hardware')
    try:
        duration = float(head.get('duration', 10.0))
        seed = int(head.get('seed', 0))
    except (TypeError, ValueError):
        raise ConfigError(f'{where}: experiment.duration/seed must be numbers') from None
    if not duration > 0:
        raise ConfigError(f'{where}: experiment.duration must be positive')
    info = head.get('info', {}) or {}
    if not isinstance(info, Mapping):
        raise ConfigError(f'{where}: experiment.info must be a mapping')
    params = parse_param_tree(tree.get('parameters'), where + ': parameters')
    stray = set(params) - set(nodes)
    if stray:
        raise ConfigError(f'{where}: parameters for {sorted(stray)[0]!r}, '
                          'which is not in experiment.nodes')
    return Experiment(
        name=str(head.get('name', path.stem)), kind=kind,
        description=str(head.get('description', '')), duration=duration, seed=seed,
        nodes=list(nodes), controller=head.get('controller'), joint=head.get('joint'),
        info=dict(info), parameters=params, source=path, definition=dict(head))


def parse_set(items: Iterable[str]) -> dict[str, dict[str, object]]:
    """``NODE.PARAM=VALUE`` strings → ``{node: {param: value}}``; VALUE is read as YAML
    (so ``28.0`` is a float, ``true`` a bool, ``[joint1, joint2]`` a list)."""
    out: dict[str, dict[str, object]] = {}
    for item in items:
        target, sep, text = item.partition('=')
        node, dot, name = target.partition('.')
        if not sep or not dot or not node or not name:
            raise ConfigError(f'--set {item!r}: expected NODE.PARAM=VALUE')
        try:
            value = yaml.safe_load(text) if text.strip() else ''
        except yaml.YAMLError:
            raise ConfigError(f'--set {item!r}: cannot read the value') from None
        if isinstance(value, Mapping) or value is None:
            raise ConfigError(f'--set {item!r}: the value must be a number, bool, string or list')
        out.setdefault(node, {})[name] = value
    return out


def base_parameters(directory: Path | None = None) -> dict[str, dict[str, object]]:
    """Merged ``config/*.yaml`` (every file but the experiments)."""
    directory = directory or config_dir()
    merged: dict[str, dict[str, object]] = {}
    for path in sorted(directory.glob('*.yaml')):
        for node, params in load_param_file(path).items():
            merged.setdefault(node, {}).update(params)
    return merged


def resolve(experiment: Experiment, specs_for: SpecsFor, *, sets: Iterable[str] = (),
            controller: str | None = None, duration: float | None = None,
            seed: int | None = None,
            base: Mapping[str, Mapping[str, object]] | None = None,
            ) -> dict[str, dict[str, Value]]:
    """Every node's complete, validated parameter set for this run (see module docstring)."""
    base = base_parameters() if base is None else base
    overrides = parse_set(sets)
    for node in overrides:
        if node not in experiment.nodes:
            raise ConfigError(f'--set {node}.…: {node!r} is not a node of experiment '
                              f'{experiment.name} ({", ".join(experiment.nodes)})')
    resolved: dict[str, dict[str, Value]] = {}
    for node in experiment.nodes:
        specs = specs_for(node)
        if specs is None:
            raise ConfigError(f'{experiment.source}: unknown node {node!r} in experiment.nodes')
        table = spec_table(specs)
        values: dict[str, Value] = {s.name: s.default for s in specs}
        layers: list[tuple[str, Mapping[str, object]]] = [
            ('config', base.get(node, {})),
            (str(experiment.source), experiment.parameters.get(node, {})),
        ]
        run: dict[str, object] = {}
        if 'controller' in table:
            chosen = controller or experiment.controller
            if chosen is not None:
                run['controller'] = chosen
        if node == 'hardware':
            run['duration'] = experiment.duration if duration is None else duration
            run['seed'] = experiment.seed if seed is None else seed
        layers.append(('command line', run))
        layers.append(('--set', overrides.get(node, {})))
        for where, layer in layers:
            _refuse_renamed(table, layer, where, node)
            try:
                values.update(validate(table, layer, f'{where}: {node}'))
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        resolved[node] = values
    return resolved


def _refuse_renamed(table: Mapping[str, ParamSpec], layer: Mapping[str, object], where: str,
                    node: str) -> None:
    """A parameter this node does not have under an old name of one it has: say the new name
    (``--set joint4_torque_servo.kp: renamed, use pd_adrc.kp``)."""
    for name in layer:
        new = RENAMED.get(name)
        if new is not None and name not in table and new in table:
            label = '--set ' if where == '--set' else f'{where}: '
            raise ConfigError(f'{label}{node}.{name}: renamed, use {new}')


def dump_parameters(resolved: Mapping[str, Mapping[str, Value]]) -> str:
    """A ROS parameter file (``node: ros__parameters:``) holding ``resolved``.

    rcl reads an empty list as a value of no type; the nodes' parameter binding takes that
    for the empty list (ecat_arm.runtime.parameter_binding)."""
    tree = {node: {'ros__parameters': dict(params)} for node, params in resolved.items()}
    return yaml.dump(tree, Dumper=_QuotingDumper, sort_keys=True)


class _QuotingDumper(yaml.SafeDumper):
    """Quotes every string: rcl's parser reads YAML 1.1, where a bare ``y`` or ``n`` (the
    impedance node's task axis ``y``) is a boolean."""


_QuotingDumper.add_representer(
    str, lambda dumper, value: dumper.represent_scalar('tag:yaml.org,2002:str', value, style="'"))
