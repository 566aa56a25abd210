"""`nmpcb params CONFIG [--profile P]`: every parameter of every node of the graph, and the unknown keys.

Each parameter comes with its value in the config (or the profile laid over it, as the nodes get
both files), its unit and meaning, from the nodes' own parameter dataclasses (each node module's
PARAMETERS, what the node declares); the unknown keys are every key of the config or profile
that no node has.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import yaml

from nmpcb_bringup import graph
from nmpcb_common.params import ParameterInfo, parameter_infos

# Parameters every node that models the car reads from the config's '/**' section.
SHARED_PREFIXES = ('vehicle.',)

SHARED_SECTION = '/**'
# Every node a config configures, by name: the graph's nodes and each planner's.
NODE_MODULES = {**graph.MODULES, **dict(graph.PLANNERS.values())}


def node_parameters(node: str) -> List[ParameterInfo]:
    """Return the parameters a node declares, in order (importing its module, not starting it)."""
    module = importlib.import_module(NODE_MODULES[node])
    return [info for prefix, cls in module.PARAMETERS for info in parameter_infos(cls, prefix)]


@dataclass
class ParameterRow:
    node: str
    info: ParameterInfo
    value: object
    given: bool          # the config (or the profile) sets it, else the default applies
    profiled: bool = False   # the profile sets it


def _sections(parameter_file: Path) -> Dict[str, dict]:
    return {name: (body or {}).get('ros__parameters') or {}
            for name, body in (yaml.safe_load(Path(parameter_file).read_text()) or {}).items()}


def config_rows(config: Path, nodes: Optional[List[str]] = None, profile: Optional[Path] = None) -> tuple:
    """(rows, unknown): the chosen nodes' parameters, and the config keys no node declares.

    The rows are every parameter of the chosen nodes (default: all, and the '/**' section once)
    with its value in the config, or in `profile` where it sets one; the unknown keys (of both
    files) are given as 'section: key'.
    """
    sections = _sections(config)
    overlay = _sections(profile) if profile is not None else {}
    for name, section in overlay.items():
        sections[name] = {**sections.get(name, {}), **section}
    shared = sections.get(SHARED_SECTION, {})
    rows, unknown, declared_shared = [], [], {}
    for node in NODE_MODULES:
        infos = node_parameters(node)
        names = {info.name for info in infos}
        own = sections.get(node, {})
        unknown += [f'{node}: {key}' for key in own if key not in names]
        for info in infos:
            if info.name.startswith(SHARED_PREFIXES):
                declared_shared.setdefault(info.name, info)
            elif nodes is None or node in nodes:
                rows.append(ParameterRow(node, info, own.get(info.name, info.default), info.name in own,
                                         info.name in overlay.get(node, {})))
    if nodes is None:
        rows = [ParameterRow(SHARED_SECTION, info, shared.get(name, info.default), name in shared,
                             name in overlay.get(SHARED_SECTION, {}))
                for name, info in declared_shared.items()] + rows
    unknown += [f'{SHARED_SECTION}: {key}' for key in shared if key not in declared_shared]
    unknown += [f'{name}: (no such node)' for name in sections if name not in NODE_MODULES and name != SHARED_SECTION]
    return rows, unknown


def _text(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()


def report(config: Path, nodes: Optional[List[str]] = None, profile: Optional[Path] = None) -> tuple:
    """(lines, unknown keys) of `nmpcb params`."""
    rows, unknown = config_rows(config, nodes, profile)
    over = f' with the profile {profile} over it' if profile is not None else ''
    lines = [f'# {config}{over}: value [unit] meaning; "(default)": neither file sets it'
             + ('; "(profile)": the profile sets it' if profile is not None else '')]
    width = max((len(r.info.name) for r in rows), default=0)
    node = None
    for row in rows:
        if row.node != node:
            node = row.node
            lines += ['', f'{node}:']
        unit = f' [{row.info.unit}]' if row.info.unit else ''
        source = ' (profile)' if row.profiled else '' if row.given else ' (default)'
        lines.append(f'  {row.info.name:<{width}}  {_text(row.value)}{unit}{source}  {row.info.doc}')
    if unknown:
        lines += ['', 'keys no node declares (typos?):'] + [f'  {key}' for key in unknown]
    return lines, unknown
