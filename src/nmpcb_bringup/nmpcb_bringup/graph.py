"""The graphs `nmpcb demo` and `nmpcb robot` start: which node runs which module with which
parameters. launch/*.launch.py start the same executables on a full ROS install."""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Dict, List, Optional

from nmpcb_bringup.launcher import NodeSpec
from nmpcb_controller.ocp import formulation_overrides

SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[3] / 'config'

SIM = 'ackermann_sim'
PERCEPTION = 'scan_to_polygons'
CONTROLLER = 'mpc_controller'
RECORDER = 'mcap_recorder'

MODULES = {
    SIM: 'nmpcb_sim.sim_node',
    PERCEPTION: 'nmpcb_perception.perception_node',
    CONTROLLER: 'nmpcb_controller.controller_node',
    RECORDER: 'nmpcb_bringup.recorder_node',
}
# The recorder buffers (subscription depth) and is not on the way to a command: when the cores
# are busy it waits, not the controller. nice 10 gives it about a tenth of a nice-0 process's
# CPU share under contention and all of an idle core.
RECORDER_NICENESS = 10

PLANNERS = {
    'neural_dubins': ('neural_dubins_planner', 'nmpcb_planner.neural_dubins_node'),
    'dubins': ('dubins_planner', 'nmpcb_planner.dubins_node'),
    'rda': ('rda_planner', 'nmpcb_planner.rda_node'),
}


def config_path(name_or_path: str) -> Path:
    """A config by name (`sim_paper`, `robot_small`) from the source tree or the installed
    share directory, or a path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml'):
        if not path.is_file():
            raise FileNotFoundError(f'config file {path} does not exist')
        return path
    candidates = [SOURCE_CONFIG_DIR / f'{name_or_path}.yaml']
    if candidates[0].is_file():
        return candidates[0]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('nmpcb_bringup')) / 'config' / f'{name_or_path}.yaml')
    except (ImportError, LookupError, OSError):
        pass
    if candidates[-1].is_file():
        return candidates[-1]
    raise FileNotFoundError(f'no config named {name_or_path!r} (looked in {", ".join(map(str, candidates))})')


def config_params(config_file: Path, cls, node: str = '/**', prefix: str = ''):
    """`cls` (a parameter dataclass) from one node's section of a parameter file: the keys
    `prefix + field`, defaults for the rest; so that in-process runs use the config's values."""
    import yaml
    data = yaml.safe_load(Path(config_file).read_text()) or {}
    section = (data.get(node) or {}).get('ros__parameters') or {}
    values = {}
    for f in fields(cls):
        if prefix + f.name in section:
            value = section[prefix + f.name]
            values[f.name] = float(value) if isinstance(f.default, float) else value
    return cls(**values)


def available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


@dataclass
class GraphChoice:
    config: Path
    planner: str = 'neural_dubins'
    controller: str = 'mdd1'
    perception: bool = True
    record_dir: Optional[Path] = None
    sim_parameters: Optional[Dict[str, object]] = None


def build_graph(choice: GraphChoice, with_sim: bool) -> List[NodeSpec]:
    """The node specs of the graph, leaving out any node whose package is not installed."""
    specs: List[NodeSpec] = []
    sim_params = dict(choice.sim_parameters or {})
    if with_sim:
        sim_params.setdefault('publish_ground_truth_obstacles', not choice.perception)
        specs.append(NodeSpec(SIM, MODULES[SIM], choice.config, sim_params))
    if choice.perception:
        specs.append(NodeSpec(PERCEPTION, MODULES[PERCEPTION], choice.config))
    planner_name, planner_module = PLANNERS[choice.planner]
    specs.append(NodeSpec(planner_name, planner_module, choice.config))
    specs.append(NodeSpec(CONTROLLER, MODULES[CONTROLLER], choice.config, formulation_overrides(choice.controller)))
    if choice.record_dir is not None:
        specs.append(NodeSpec(RECORDER, MODULES[RECORDER], choice.config, {'output': str(choice.record_dir)},
                              niceness=RECORDER_NICENESS))
    return [s for s in specs if available(s.module)]
