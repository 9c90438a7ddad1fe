"""A stand-in actuator driver, live (issue 31): the project's plant stage in real time,
published the way a real driver would - sensor_msgs/JointState (position, velocity of joint
``rod``), two sensor_msgs/FluidPressure - on the topics of config/mappings/example.yaml, the
valve command taken as std_msgs/Float64 on its command topic.

``python test/live_driver.py SCENARIO.yaml [BAG]``: the plant, fault and sensor groups of the
file (``fault.t_f_s`` is simulated time = k T since the first sample). A 1/T steady-clock timer
integrates each elapsed period with the last command received held and publishes its sample,
stamped with its sample time (first tick + k T, a driver with its own clock); a late tick
publishes every sample it missed too, as a driver's hardware-timed sampling loop would. Until
SIGINT/SIGTERM; then writes ``BAG`` (the driver's topics as recorded by their stamps: every
message it published, every command it received at its arrival on the same clock; ROS-free
BagWriter) and prints one
``LIVE_DRIVER`` JSON line (samples, commands received, largest leak flow).
"""
import json
import sys
import time

from driver_bag import CMD, JOINTS, PA, PB


def write_bag(path, published, commands):
    from hydro_ftc.bag import cdr
    from hydro_ftc.bag.writer import BagWriter
    with BagWriter(path) as w:
        w.add_topic(JOINTS, cdr.JOINT_STATE)
        w.add_topic(PA, cdr.FLUID_PRESSURE)
        w.add_topic(PB, cdr.FLUID_PRESSURE)
        w.add_topic(CMD, cdr.FLOAT64)
        events = [(ns, i, m) for ns, i, m in published] + [(ns, 3, cdr.encode_float64(u))
                                                           for ns, u in commands]
        for ns, i, data in sorted(events, key=lambda e: e[0]):
            w.write((JOINTS, PA, PB, CMD)[i], data, ns)


def main(path, bag=None):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure, JointState
    from std_msgs.msg import Float64

    from hydro_ftc.bag import cdr
    from hydro_ftc.core.engine import PlantStage
    from hydro_ftc.core.params import load_scenario
    from hydro_ftc.graph_env import apply_to_current_process
    from hydro_ftc.ros.spin import init, spin, teardown

    apply_to_current_process()
    stage = PlantStage(load_scenario(path))
    T = stage.period_s
    stop = init(args=['live_driver'])
    import rclpy
    node = rclpy.create_node('actuator_driver')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(JointState, JOINTS, qos),
            node.create_publisher(FluidPressure, PA, qos),
            node.create_publisher(FluidPressure, PB, qos)]
    run = {'u': 0.0, 'commands': 0, 'samples': 0, 'max_leak_lpm': 0.0, 't0': None}
    published, commands = [], []  # for the bag: (time ns, topic index, bytes), (time ns, u)

    def on_command(msg):
        run['u'] = float(msg.data)
        run['commands'] += 1
        if bag and run['t0'] is not None:  # on the driver's sample clock
            commands.append((run['base_ns'] + time.monotonic_ns() - run['t0_ns'], run['u']))

    def tick():
        now = time.monotonic()
        if run['t0'] is None:
            run['t0'], run['t0_ns'], run['base_ns'] = now, time.monotonic_ns(), time.time_ns()
        due = int((now - run['t0']) / T)
        if due < run['samples']:
            return
        while run['samples'] <= due:  # late: every sample still published (a sampling loop)
            k = run['samples']
            if k:
                stage.apply(run['u'], command_sample=k - 1)
            state, truth = stage.sample(k)
            ns = run['base_ns'] + round(k * T * 1e9)  # stamped at its sample time
            msgs = (cdr.encode_joint_state(ns, ['rod'], [state.y_m], [state.v_mps]),
                    cdr.encode_fluid_pressure(ns, state.p1_pa),
                    cdr.encode_fluid_pressure(ns, state.p2_pa))
            for i, (pub, data) in enumerate(zip(pubs, msgs)):
                pub.publish(data)
                if bag:
                    published.append((ns + 1000 * i, i, data))
            run['samples'] += 1
            run['max_leak_lpm'] = max(run['max_leak_lpm'], abs(truth.fault_leak_lpm))

    node.create_subscription(Float64, CMD, on_command, qos)
    from rclpy.clock import Clock, ClockType
    node.create_timer(T, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        spin(node, stop_signals=stop)
    finally:
        if bag:
            write_bag(bag, published, commands)
        shown = {k: run[k] for k in ('samples', 'commands', 'max_leak_lpm')}
        print('LIVE_DRIVER ' + json.dumps(shown), flush=True)
        teardown(node, stop)


if __name__ == '__main__':
    main(*sys.argv[1:3])
