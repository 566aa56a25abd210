r"""The nmpcb stack without the simulator, for the car's own drivers (what `nmpcb robot` starts).

It runs scan_to_polygons, the chosen planner, mpc_controller; optionally mcap_recorder, and
ackermann_adapter for drivers that take AckermannDriveStamped on `drive`.

    ros2 launch nmpcb_bringup robot.launch.py config:=robot_small planner:=dubins \
        scan_topic:=/front/scan cmd_vel_topic:=/vesc/cmd_vel ackermann_adapter:=true

The nodes and their per-run parameters come from `nmpcb_bringup.graph.build_graph`, the table
`nmpcb demo` and `nmpcb robot` use, so the two ways of starting the graph cannot drift apart.
sim.launch.py starts the same graph plus the simulator through `graph_launch_description`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

from nmpcb_bringup import graph
from nmpcb_common.config import config_path, profile_path

# The topics a driver may name differently: launch argument -> the name every node uses.
DRIVER_TOPICS = {'scan_topic': 'scan', 'odom_topic': 'odom', 'cmd_vel_topic': 'cmd_vel'}
FLAGS = ('true', 'false')


def declare_arguments(with_sim: bool) -> List[DeclareLaunchArgument]:
    args = [
        DeclareLaunchArgument('config', default_value='sim_paper' if with_sim else 'robot_small',
                              description='parameter file: a name in config/ (sim_paper, robot_small) or a YAML path'),
        DeclareLaunchArgument('namespace', default_value='', description='ROS namespace of every node'),
        DeclareLaunchArgument('use_sim_time', default_value='false', choices=FLAGS,
                              description='nodes follow /clock'
                              + (' (the simulator then publishes it)' if with_sim else '')),
        DeclareLaunchArgument('planner', default_value='neural_dubins', choices=list(graph.PLANNERS),
                              description='which planner node runs'),
        DeclareLaunchArgument('controller', default_value='mdd1', choices=list(graph.CONTROLLERS),
                              description="mpc_controller's formulation"),
        DeclareLaunchArgument('autostart', default_value='true', choices=FLAGS,
                              description='bring the lifecycle nodes (controller, planner) to active at start-up; '
                                          'false: a lifecycle manager does'),
        DeclareLaunchArgument('record', default_value='false', choices=FLAGS,
                              description='record an MCAP bag with mcap_recorder'),
        DeclareLaunchArgument('record_output', default_value='',
                              description='bag folder; empty = rosbag2_<date>-<time> in the current directory'),
        DeclareLaunchArgument('view', default_value='false', choices=FLAGS,
                              description='serve the topics to Foxglove with live_view (ws://127.0.0.1:8765)'),
    ]
    args += [DeclareLaunchArgument(arg, default_value=topic, description=f'the driver\'s name for `{topic}`')
             for arg, topic in DRIVER_TOPICS.items()]
    if with_sim:
        args += [
            DeclareLaunchArgument('scenario', default_value='',
                                  description="the simulator's scenario (embedded name or YAML path); "
                                              "empty = the config's"),
            DeclareLaunchArgument('seed', default_value='0', description='seed of the LiDAR noise'),
            DeclareLaunchArgument('ground_truth', default_value='false', choices=FLAGS,
                                  description="feed the simulator's true obstacles instead of perception"),
            DeclareLaunchArgument('profile', default_value='',
                                  description="the simulator's perturbations over the config: a name in "
                                              'config/profiles/ (realistic, harsh) or a YAML path; empty = none'),
        ]
    else:
        args += [
            DeclareLaunchArgument('ackermann_adapter', default_value='false', choices=FLAGS,
                                  description='start ackermann_adapter: cmd_vel -> drive (AckermannDriveStamped)'),
            DeclareLaunchArgument('drive_topic', default_value='drive',
                                  description="the driver's name for `drive`"),
        ]
    return args


def own_section(config: Path, node_name: str) -> Dict[str, object]:
    """Return the parameters under the node's own name in a config file.

    rcl matches such a section only for a node without a namespace, so a namespaced node is
    given it explicitly.
    """
    sections = yaml.safe_load(config.read_text()) or {}
    for key in (node_name, '/' + node_name):
        if key in sections:
            return dict(sections[key].get('ros__parameters', {}))
    return {}


def graph_nodes(context, with_sim: bool) -> List[Node]:
    arg = context.launch_configurations
    config = config_path(arg['config'])
    use_sim_time = arg['use_sim_time'] == 'true'
    record = arg['record'] == 'true'
    sim_parameters: Dict[str, object] = {}
    profile = profile_path(arg['profile']) if with_sim and arg['profile'] else None
    if with_sim:
        sim_parameters['seed'] = int(arg['seed'])
        if arg['scenario']:
            sim_parameters['scenario'] = arg['scenario']
        # The simulator never runs on sim time; it is the clock.
        sim_parameters['publish_clock'] = use_sim_time
    record_dir = None
    if record:
        from nmpcb_bag.recorder_node import default_bag_name
        record_dir = Path(arg['record_output'] or default_bag_name())
    adapter = not with_sim and arg['ackermann_adapter'] == 'true'
    choice = graph.GraphChoice(config=config, planner=arg['planner'], controller=arg['controller'],
                               perception=not (with_sim and arg['ground_truth'] == 'true'),
                               record_dir=record_dir, sim_parameters=sim_parameters, ackermann_adapter=adapter,
                               profile=profile, view=arg['view'] == 'true')
    specs = graph.build_graph(choice, with_sim)

    namespace = arg['namespace']
    remappings = [(topic, arg[name]) for name, topic in DRIVER_TOPICS.items()]
    if adapter:
        remappings.append(('drive', arg['drive_topic']))
    nodes = []
    for spec in specs:
        parameters: List[object] = []
        for params_file in (spec.params_file, spec.profile):
            if params_file is not None:
                parameters.append(str(params_file))
                if namespace:
                    parameters.append(own_section(params_file, spec.name))
        per_run = dict(spec.parameters)
        if spec.name != graph.SIM:
            per_run['use_sim_time'] = use_sim_time
        if spec.name in graph.MANAGED:
            per_run['autostart'] = arg['autostart'] == 'true'
        parameters.append(per_run)
        nodes.append(Node(package=graph.package_of(spec), executable=spec.name, name=spec.name,
                          namespace=namespace, parameters=parameters, remappings=remappings,
                          prefix=f'nice -n {spec.niceness}' if spec.niceness else None, output='screen'))
    return nodes


def graph_launch_description(with_sim: bool) -> LaunchDescription:
    return LaunchDescription([*declare_arguments(with_sim),
                              OpaqueFunction(function=graph_nodes, kwargs={'with_sim': with_sim})])


def generate_launch_description() -> LaunchDescription:
    return graph_launch_description(with_sim=False)
