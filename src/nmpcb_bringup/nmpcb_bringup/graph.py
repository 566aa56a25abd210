"""The graphs `nmpcb demo` and `nmpcb robot` start: which node runs which module with which parameters.

launch/*.launch.py start the same executables on a full ROS install.
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

from nmpcb_bringup.launcher import NodeSpec
from nmpcb_controller import formulations

SIM = 'ackermann_sim'
PERCEPTION = 'scan_to_polygons'
CONTROLLER = 'mpc_controller'
RECORDER = 'mcap_recorder'
ADAPTER = 'ackermann_adapter'
LIVE_VIEW = 'live_view'

# Node name -> the module it runs. Every node's console script is named as the node, in the
# package the module's first part names (the launch files rely on it).
MODULES = {
    SIM: 'nmpcb_sim.sim_node',
    PERCEPTION: 'nmpcb_perception.perception_node',
    CONTROLLER: 'nmpcb_controller.controller_node',
    RECORDER: 'nmpcb_bag.recorder_node',
    ADAPTER: 'nmpcb_controller.ackermann_adapter_node',
    LIVE_VIEW: 'nmpcb_bringup.live_view_node',
}
# The recorder buffers (subscription depth) and is not on the way to a command: when the cores
# are busy it waits, not the controller. nice 10 gives it about a tenth of a nice-0 process's
# CPU share under contention and all of an idle core.
RECORDER_NICENESS = 10
# The live view too: what a viewer sees may lag; the commands must not.
LIVE_VIEW_NICENESS = 10

# Planner choice -> (node name, module).
PLANNERS = {
    'neural_dubins': ('neural_dubins_planner', 'nmpcb_planner.neural_dubins_node'),
    'dubins': ('dubins_planner', 'nmpcb_planner.dubins_node'),
    'rda': ('rda_planner', 'nmpcb_planner.rda_node'),
}
# Controller choice: the formulations mpc_controller has (nmpcb_controller.formulations).
CONTROLLERS = formulations.NAMES
# Lifecycle (managed) nodes: their `autostart` parameter brings them to active, unless a
# lifecycle manager is to do it.
MANAGED = (CONTROLLER, PLANNERS['neural_dubins'][0], PLANNERS['dubins'][0])


class NotInstalled(RuntimeError):
    """A node the graph needs whose package is not installed here."""


def available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def package_of(spec: NodeSpec) -> str:
    return spec.module.partition('.')[0]


@dataclass
class GraphChoice:
    config: Path
    planner: str = 'neural_dubins'
    controller: str = 'mdd1'
    perception: bool = True
    record_dir: Optional[Path] = None
    sim_parameters: Optional[Dict[str, object]] = None
    # The simulator's perturbations, laid over the config (config/profiles/; None: the kind car).
    profile: Optional[Path] = None
    # cmd_vel -> `drive` (AckermannDriveStamped) through ackermann_adapter, for such drivers.
    ackermann_adapter: bool = False
    # The graph's topics over the Foxglove WebSocket protocol (live_view).
    view: bool = False


def build_graph(choice: GraphChoice, with_sim: bool) -> List[NodeSpec]:
    """Return the node specs of the graph.

    NotInstalled when a node's package is missing: a car must not start without its planner or
    controller.
    """
    specs: List[NodeSpec] = []
    sim_params = dict(choice.sim_parameters or {})
    if with_sim:
        sim_params.setdefault('publish_ground_truth_obstacles', not choice.perception)
        specs.append(NodeSpec(SIM, MODULES[SIM], choice.config, sim_params, profile=choice.profile))
    if choice.perception:
        specs.append(NodeSpec(PERCEPTION, MODULES[PERCEPTION], choice.config))
    planner_name, planner_module = PLANNERS[choice.planner]
    specs.append(NodeSpec(planner_name, planner_module, choice.config))
    controller = formulations.parameter_overrides(choice.controller)
    if choice.ackermann_adapter:
        # One publisher on `drive`: the adapter's, which has the watchdog.
        controller['publish_drive'] = False
    specs.append(NodeSpec(CONTROLLER, MODULES[CONTROLLER], choice.config, controller))
    if choice.ackermann_adapter:
        specs.append(NodeSpec(ADAPTER, MODULES[ADAPTER], choice.config))
    if choice.record_dir is not None:
        specs.append(NodeSpec(RECORDER, MODULES[RECORDER], choice.config, {'output': str(choice.record_dir)},
                              niceness=RECORDER_NICENESS))
    if choice.view:
        specs.append(NodeSpec(LIVE_VIEW, MODULES[LIVE_VIEW], choice.config, niceness=LIVE_VIEW_NICENESS))
    missing = sorted(s.name for s in specs if not available(s.module))
    if missing:
        raise NotInstalled(f'nmpcb: not installed in this workspace: {", ".join(missing)} '
                           '(build and source the workspace that has them)')
    return specs
