r"""The full message definition rosbag2 stores in an MCAP schema (encoding `ros2msg`).

It is the root type's .msg text, then each dependency not yet written, depth first in sorted
order, as "\n" + 80 '=' + "\nMSG: pkg/Type\n" + its text. The same walk as rosbag2_cpp's
LocalMessageDefinitionSource, so our schemas are byte-identical to `ros2 bag record`'s.

Interface files are found under `<prefix>/share/<pkg>/` via ament_index_python; the PyPI
wheels set no AMENT_PREFIX_PATH, so the running Python's prefix is searched as well.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Dict, Optional, Set, Tuple

SEPARATOR = '=' * 80
# A field's type at the start of a line: "pkg/Type[] name", "Type name", "uint8 X=1".
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string'}
_MAX_DEPTH = 50


class DefinitionNotFound(LookupError):
    """No interface file for a type in any searched prefix."""


def split_type_name(type_name: str) -> Tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', Type)."""
    parts = type_name.split('/')
    if len(parts) == 2 and all(parts):
        return parts[0], 'msg', parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise ValueError(f'not a ROS type name: {type_name!r} (expected pkg/msg/Type)')


def package_share_directory(package: str) -> Optional[Path]:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            return Path(get_package_share_directory(package, print_warning=False))
        except (PackageNotFoundError, EnvironmentError):
            pass
    except ImportError:
        pass
    marker = Path(sys.prefix, 'share', 'ament_index', 'resource_index', 'packages', package)
    share = Path(sys.prefix, 'share', package)
    return share if marker.exists() and share.is_dir() else None


def _interface_text(package: str, namespace: str, name: str) -> str:
    share = package_share_directory(package)
    if share is not None:
        candidates = [share / namespace / f'{name}.msg']
        if namespace == 'srv' and name.endswith('_Event'):
            # A service's event topic: rosbag2 stores the .srv text for it.
            candidates.append(share / 'srv' / f'{name[:-len("_Event")]}.srv')
        for path in candidates:
            if path.is_file():
                return path.read_text(encoding='utf-8')
    raise DefinitionNotFound(f'{package}/{namespace}/{name}')


def _dependencies(text: str, package: str) -> Set[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return deps


def message_definition(type_name: str) -> str:
    """Return the concatenated `ros2msg` definition of a type.

    Raises DefinitionNotFound (naming the missing type) or ValueError for a malformed name.
    """
    cache: Dict[str, str] = {}
    seen: Set[str] = set()

    def text_of(name: str) -> str:
        if name not in cache:
            cache[name] = _interface_text(*split_type_name(name))
        return cache[name]

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f'definition of {type_name} nests too deeply')
        package = split_type_name(name)[0]
        result = text_of(name)
        for dep in sorted(_dependencies(result, package)):
            if dep not in seen:
                seen.add(dep)
                result += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
        return result

    return append(type_name, _MAX_DEPTH)


def type_hash(type_name: str) -> str:
    """Return the RIHS01 type hash of a type (what a live publisher reports).

    It is read from the .json file rosidl installs next to its .msg; '' when it cannot be found.
    """
    package, namespace, name = split_type_name(type_name)
    share = package_share_directory(package)
    if share is None:
        return ''
    try:
        document = json.loads((share / namespace / f'{name}.json').read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return ''
    full_name = f'{package}/{namespace}/{name}'
    return next((h.get('hash_string', '') for h in document.get('type_hashes', [])
                 if h.get('type_name') == full_name), '')
