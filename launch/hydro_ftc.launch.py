"""The node graph as a ROS 2 launch file (Jazzy ``launch`` / ``launch_ros``).

    ros2 launch hydro_ftc hydro_ftc.launch.py [scenario:=case1] [mode:=realtime|lockstep]
                                              [controller:=nrc|ftc] [record:=true|false]
                                              [compose:=false|true]
                                              [use_intra_process_comms:=true|false]

Starts plant, controller and detector (and the recorder with ``record:=true``), each with the
parameter files ``hydro-ftc run`` uses: ``<share>/config/hydro_ftc.yaml``, then
``<share>/config/scenarios/<scenario>.yaml``, then ``mode`` and ``design.controller``. With
the recorder, the other nodes wait for it (``observers``) and, in lockstep, it logs in
simulated time (``<share>/config/recorder_<mode>.yaml``: ``sim_time_from_clock``); the bag
goes to ``rosbag2_<date>-<time>`` in the working directory. ``compose:=true``: the same nodes,
with the same names and parameter files, in one process (the ``graph`` executable,
``hydro_ftc.ros.host``) instead of one process each, their per-sample topics delivered in the
process (``use_intra_process_comms:=false``: all through DDS; the parameter of that name).
``hydro-ftc run`` adds what a launch file
does not: CPU placement, the controller's real-time priority, supervision (one node failing
stops all), ``run.json``.

The nodes run until Ctrl-C (``continuous: true``, the node default) and publish their
parameters on the latched ``/hydro/run_config``, so the recorder's bag (or one of a plain
``ros2 bag record``) carries them: ``hydro-ftc analyze`` of such a bag needs no params.yaml.

Only constructs of the Jazzy releases are used (launch 3.4.3, launch_ros 0.26.6):
``PathJoinSubstitution`` takes a flat list of str / Substitution, ``Node(parameters=...)`` a
list of parameter files (each a str, a Substitution or a list of them) and dicts.
test/test_launch_file.py evaluates this file against stand-ins that refuse what those
versions refuse.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    share = FindPackageShare('hydro_ftc')
    scenario = LaunchConfiguration('scenario')
    mode = LaunchConfiguration('mode')
    record = LaunchConfiguration('record')
    is_record = PythonExpression(["'", record, "'.lower() == 'true'"])
    compose = LaunchConfiguration('compose')
    parameters = [
        PathJoinSubstitution([share, 'config', 'hydro_ftc.yaml']),
        # a parameter file given as a list of substitutions is their concatenation; the
        # PathJoinSubstitution items themselves must each be a str or a Substitution (a nested
        # list is refused by launch 3.4.3's normalize_to_list_of_substitutions)
        [PathJoinSubstitution([share, 'config', 'scenarios', scenario]), '.yaml'],
        {
            'mode': ParameterValue(mode, value_type=str),
            'design.controller': ParameterValue(LaunchConfiguration('controller'),
                                                value_type=str),
            'observers': ParameterValue(
                PythonExpression(["'recorder' if ", is_record, " else ''"]), value_type=str),
            'use_intra_process_comms': ParameterValue(
                LaunchConfiguration('use_intra_process_comms'), value_type=bool),
        },
    ]
    # a block of the recorder's own (a dict would be /** and refused by the loop nodes)
    recorder_parameters = parameters + [
        [PathJoinSubstitution([share, 'config', 'recorder_']), mode, '.yaml']]
    composed = PythonExpression(["'recorder,' if ", is_record, " else ''"])
    separate = UnlessCondition(compose)
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='case1',
                              description='scenario file config/scenarios/<scenario>.yaml'),
        DeclareLaunchArgument('mode', default_value='realtime',
                              choices=['realtime', 'lockstep'], description='graph mode'),
        DeclareLaunchArgument('controller', default_value='ftc', choices=['nrc', 'ftc'],
                              description='design.controller'),
        DeclareLaunchArgument('record', default_value='true', choices=['true', 'false'],
                              description='start the recorder (rosbag2/MCAP bag)'),
        DeclareLaunchArgument('compose', default_value='false', choices=['true', 'false'],
                              description='the nodes in one process (executable graph)'),
        DeclareLaunchArgument('use_intra_process_comms', default_value='true',
                              choices=['true', 'false'],
                              description='composed: per-sample topics delivered in the process'),
        Node(package='hydro_ftc', executable='recorder', name='recorder', output='screen',
             parameters=recorder_parameters, condition=IfCondition(PythonExpression(
                 [is_record, " and '", compose, "' != 'true'"]))),
        Node(package='hydro_ftc', executable='controller', name='controller', output='screen',
             parameters=parameters, condition=separate),
        Node(package='hydro_ftc', executable='detector', name='detector', output='screen',
             parameters=parameters, condition=separate),
        Node(package='hydro_ftc', executable='plant', name='plant', output='screen',
             parameters=parameters, condition=separate),
        Node(package='hydro_ftc', executable='graph', output='screen',
             arguments=['--nodes', [composed, 'controller,detector,plant']],
             parameters=recorder_parameters, condition=IfCondition(compose)),
    ])
