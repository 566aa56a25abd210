"""Parameters: one way to write, document and list them.

Every tunable lives in a frozen dataclass whose fields are made with `param(default, unit, doc)`:
the default, its SI unit ('' where it has none: counts, flags, names, ratios) and what it means.
Nodes declare one ROS parameter per field from it (nmpcb_common.node), `nmpcb params CONFIG`
lists them from it, and config/*.yaml give their values. Pure Python; no ROS.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, List


def param(default: Any, unit: str, doc: str) -> Any:
    """Make a parameter dataclass field with its default, SI unit ('' for none) and meaning."""
    if not doc:
        raise ValueError('every parameter says what it means')
    return field(default=default, metadata={'unit': unit, 'doc': doc})


@dataclass(frozen=True)
class ParameterInfo:
    name: str         # as declared: prefix.field
    default: Any
    unit: str
    doc: str

    @property
    def description(self) -> str:
        """The text of the ROS parameter's descriptor: the meaning, then the unit."""
        return f'{self.doc} [{self.unit}]' if self.unit else self.doc


def field_default(f: dataclasses.Field) -> Any:
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def field_info(cls, f: dataclasses.Field, name: str) -> ParameterInfo:
    """Return the parameter a dataclass field declares as `name`; TypeError when it was not made with param()."""
    if 'doc' not in f.metadata or 'unit' not in f.metadata:
        raise TypeError(f'{cls.__name__}.{f.name} is not documented: make it with param(default, unit, doc)')
    return ParameterInfo(name, field_default(f), f.metadata['unit'], f.metadata['doc'])


def parameter_infos(cls, prefix: str = '') -> List[ParameterInfo]:
    """Every parameter of a parameter dataclass, nested dataclasses flattened as prefix.field."""
    infos = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        default = field_default(f)
        if dataclasses.is_dataclass(default):
            infos += parameter_infos(type(default), f'{prefix}{f.name}.')
        else:
            infos.append(field_info(cls, f, prefix + f.name))
    return infos
