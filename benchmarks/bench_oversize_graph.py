"""What oversize stray samples cost a realtime graph (issue 14, case 5), through a real run.

    flock /tmp/hydro_heavy.lock .venv/bin/python benchmarks/bench_oversize_graph.py [--mb 8]
                                                       [--stock [--stock-qos default]]

Each run: a fault-free 3 s realtime ``hydro-ftc run`` (no recorder) with an observer and a plain
rclpy node ``intruder`` in this process (the set-up of ``test/test_graph_traffic.py``); once the
run passed sample 1500 the intruder publishes two ``--mb`` MB ``Float64MultiArray`` on
``/hydro/state``. Prints, per run, what the loop lost: the plant's fail-safe samples and trips
(``command_timeout_s`` = 20 ms without a valid command), the periods its timer skipped, the
samples the detector never received, and the oversize rejections counted by controller and
detector (a sample DDS dropped is not counted: it never reached the node). ``--stock``: the
intruder is a process of its own with Fast DDS's stock settings (no project profile; as
``ros2 bag play`` or any other ROS tool on the machine; test/stock_intruder.py), started with
the run, its samples serialized before, published at sample 1500 as bytes; ``--stock-qos
default``: with rclpy's default QoS (``ros2 topic pub``; an infinite liveliness lease, which
the graph's readers never match, hydro_ftc.ros.qos) instead of the graph's own profile (a bag
of the graph played back). A benchmark: nothing
is asserted. To compare two checkouts (say two DDS profiles), run it in each, interleaved.

Measured on the 2-core VM (docs/security.md, the oversize bullet).
"""
import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def one_run(tmp, mb, stock=False, stock_qos='graph'):
    """(run.json) of one run with two ``mb`` MB states injected at sample 1500."""
    sys.path.insert(0, str(ROOT / 'test'))
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from test_graph_traffic import run_with

    from hydro_ftc.core import topics

    def inject(probe, intruder):
        big = Float64MultiArray()
        n = len(topics.STATE_FIELDS)
        big.layout.dim = [MultiArrayDimension(label=','.join(topics.STATE_FIELDS), size=n,
                                              stride=n)]
        big.data = [math.pi] * int(mb * (1 << 17))  # 8 bytes each
        for _ in range(2):
            intruder.publish(topics.STATE, big, 3)
    stock_intruder = []
    prepare = None
    if stock:
        from stock_intruder import StockIntruder

        def inject(probe, intruder):  # noqa: F811 - the stock variant
            stock_intruder[0].go()

        def prepare(probe):
            stock_intruder.append(StockIntruder(probe.domain_id, mb, stock_qos))
    from bench_reliable_repair import udp_counters
    before = udp_counters()
    try:
        code, run, _, _, _ = run_with(tmp, 'realtime', inject, prepare=prepare)
        run['udp_rcvbuf_errors'] = udp_counters()[1] - before[1]
    finally:
        for s in stock_intruder:
            s.close()
    if stock_intruder:
        run['intruder'] = '; '.join(stock_intruder[0].lines)
    return code, run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--mb', type=float, default=8.0, help='size of each stray sample, MB')
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--stock', action='store_true',
                    help='the intruder: a process of its own with stock Fast DDS settings')
    ap.add_argument('--stock-qos', choices=('graph', 'default'), default='graph',
                    help="the stock intruder's QoS: the graph's per-sample profile, or rclpy's "
                         'default')
    args = ap.parse_args(argv)
    if args.stock:
        print(f'two {args.mb:g} MB stray states from a stock-profile process ({args.stock_qos} '
              'QoS) at sample 1500 of a 3 s realtime run (3000 samples)')
    else:
        print(f'two {args.mb:g} MB stray states at sample 1500 of a 3 s realtime run '
              '(3000 samples)')
    print('run  exit  fail-safe samples  trips  timer periods skipped  detector never received'
          '  oversize counted (controller, detector)')
    for i in range(args.runs):
        code, run = one_run(Path(tempfile.mkdtemp(prefix='bench_oversize_')), args.mb,
                            args.stock, args.stock_qos)
        plant = run['plant_summary']
        det = run['node_summaries'].get('detector', {})
        rejected = run['traffic']['rejected_inputs']
        counted = [rejected.get(n, {}).get('/hydro/state oversize', 0)
                   for n in ('controller', 'detector')]
        print(f'{i + 1:>3}  {code:>4}  {plant["failsafe_samples"]:>17}  '
              f'{plant["failsafe_trips"]:>5}  {plant["ticks_missed"]:>21}  '
              f'{det.get("samples_missing", 0):>24}  {tuple(counted)}'
              f'  plant-late trips {plant.get("failsafe_trips_plant_late")}, machine-wide UDP '
              f'receive-buffer drops {run.get("udp_rcvbuf_errors")}'
              + (f'  intruder: {run.get("intruder") or "-"}; named: '
                 f'{sorted(run["traffic"]["stray_publishers"])}' if args.stock else ''))
    print(json.dumps({'mb': args.mb, 'runs': args.runs, 'stock': args.stock,
                      'stock_qos': args.stock_qos if args.stock else None}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
