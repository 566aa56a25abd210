"""`nmpcb params CONFIG`: every parameter of every node of the graph, and the unknown keys.

Each parameter comes with its value in the config, its unit and meaning, from the nodes' own
parameter dataclasses (each node module's PARAMETERS, what the node declares); the unknown keys
are every key of the config that no node has.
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
    given: bool          # the config sets it (else the default applies)


def config_rows(config: Path, nodes: Optional[List[str]] = None) -> tuple:
    """(rows, unknown): the chosen nodes' parameters, and the config keys no node declares.

    The rows are every parameter of the chosen nodes (default: all, and the '/**' section once)
    with its value in the config; the unknown keys are given as 'section: key'.
    """
    sections: Dict[str, dict] = {name: (body or {}).get('ros__parameters') or {}
                                 for name, body in (yaml.safe_load(Path(config).read_text()) or {}).items()}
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
                rows.append(ParameterRow(node, info, own.get(info.name, info.default), info.name in own))
    if nodes is None:
        rows = [ParameterRow(SHARED_SECTION, info, shared.get(name, info.default), name in shared)
                for name, info in declared_shared.items()] + rows
    unknown += [f'{SHARED_SECTION}: {key}' for key in shared if key not in declared_shared]
    unknown += [f'{name}: (no such node)' for name in sections if name not in NODE_MODULES and name != SHARED_SECTION]
    return rows, unknown


def _text(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()


def report(config: Path, nodes: Optional[List[str]] = None) -> tuple:
    """(lines, unknown keys) of `nmpcb params`."""
    rows, unknown = config_rows(config, nodes)
    lines = [f'# {config}: value [unit] meaning; "(default)": the config does not set it']
    width = max((len(r.info.name) for r in rows), default=0)
    node = None
    for row in rows:
        if row.node != node:
            node = row.node
            lines += ['', f'{node}:']
        unit = f' [{row.info.unit}]' if row.info.unit else ''
        default = '' if row.given else ' (default)'
        lines.append(f'  {row.info.name:<{width}}  {_text(row.value)}{unit}{default}  {row.info.doc}')
    if unknown:
        lines += ['', 'keys no node declares (typos?):'] + [f'  {key}' for key in unknown]
    return lines, unknown
