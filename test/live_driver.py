"""A stand-in actuator driver, live (issue 31): the project's plant stage in real time,
published the way a real driver would - sensor_msgs/JointState (position, velocity of joint
``rod``), two sensor_msgs/FluidPressure - on the topics of config/mappings/example.yaml, the
valve command taken as std_msgs/Float64 on its command topic.

``python test/live_driver.py SCENARIO.yaml [BAG]``: the plant, fault and sensor groups of the
file; ``fault.t_f_s`` counts from the graph's run start (the run's sample 0, whose driver stamp
the adapter's run status names: ``driver_stamp0_ns``), not from the driver's own start - the
driver runs before the graph does. A 1/T steady-clock timer integrates each elapsed period
with the last command received held and publishes its sample, stamped with its sample time
(first tick + k T, a driver with its own clock); a late tick publishes every sample it missed
too, as a driver's hardware-timed sampling loop would. Until SIGINT/SIGTERM; then writes
``BAG`` (the driver's topics by their stamps from the run's sample 0 on - t = 0 of the
reference trajectory, as a recording started with the run -: every message it published,
every command it received at its arrival on the same clock - a command that came after a
sample's time but before the tick that integrated the period ending there is dated just
before that sample; ROS-free BagWriter) and prints one ``LIVE_DRIVER`` JSON line (samples,
commands received, largest leak flow, the run's sample 0).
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
    from std_msgs.msg import Float64, String

    from hydro_ftc.core.topics import RUN_STATUS
    from hydro_ftc.ros.qos import LATCHED

    from hydro_ftc.bag import cdr
    from hydro_ftc.core.engine import PlantStage
    from hydro_ftc.core.params import load_scenario
    from hydro_ftc.graph_env import apply_to_current_process
    from hydro_ftc.ros.spin import init, spin, teardown

    apply_to_current_process()
    fault = load_scenario(path).fault
    stage = PlantStage(load_scenario(path, {'fault.ct': 0.0}))
    T = stage.period_s
    stop = init(args=['live_driver'])
    import rclpy
    node = rclpy.create_node('actuator_driver')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(JointState, JOINTS, qos),
            node.create_publisher(FluidPressure, PA, qos),
            node.create_publisher(FluidPressure, PB, qos)]
    run = {'u': 0.0, 'commands': 0, 'samples': 0, 'max_leak_lpm': 0.0, 't0': None, 's0': None}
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
        first_ns = run['base_ns'] + round(run['samples'] * T * 1e9)
        late = [c for c in commands[-8:] if c[0] >= first_ns]
        if late:  # came after the sample's time, before this tick: they act over the period
            # that ends there, and the bag says so (else its timeline is not the run's)
            del commands[-len(late):]
            commands.extend((first_ns - 1000 * (len(late) - i), u) for i, (_, u) in
                            enumerate(late))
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

    def on_run_status(msg):  # the adapter names the driver stamp of the run's sample 0
        stamp0 = json.loads(msg.data).get('driver_stamp0_ns')
        if stamp0 is not None and run['s0'] is None and run['t0'] is not None:
            run['s0'] = round((stamp0 - run['base_ns']) / (T * 1e9))
            if fault.ct > 0.0:  # the onset counts from the run's start
                stage.set_fault(ct=fault.ct, mu=fault.mu, t_f_s=run['s0'] * T + fault.t_f_s)

    node.create_subscription(Float64, CMD, on_command, qos)
    node.create_subscription(String, RUN_STATUS, on_run_status, LATCHED)
    from rclpy.clock import Clock, ClockType
    node.create_timer(T, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        spin(node, stop_signals=stop)
    finally:
        if bag:  # as recorded from the run's start: t = 0 of the bag is the run's (the
            # detector's reference trajectory; a bag from the driver's own start shifts it)
            start = run['base_ns'] + round((run['s0'] or 0) * T * 1e9) if run['t0'] else 0
            write_bag(bag, [e for e in published if e[0] >= start],
                      [c for c in commands if c[0] >= start])
        shown = {k: run[k] for k in ('samples', 'commands', 'max_leak_lpm', 's0')}
        print('LIVE_DRIVER ' + json.dumps(shown), flush=True)
        teardown(node, stop)


if __name__ == '__main__':
    main(*sys.argv[1:3])
