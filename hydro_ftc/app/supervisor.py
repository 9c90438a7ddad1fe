"""Process supervision of ``hydro-ftc run``: the children, their death, signals, stop order.

* Every node is a child in its own session (process group), logging to ``DIR/logs/<x>.log``,
  with ``PR_SET_PDEATHSIG`` = SIGTERM set in its ``preexec_fn``: if the launcher dies, even by
  SIGKILL, the kernel sends each child SIGTERM (a graceful shutdown; the recorder closes its
  bag), so nothing is orphaned.
* :meth:`Supervisor.check` is called by the run loop every 50 ms and returns the first
  *unexpected* exit: any child exiting non-zero or by a signal, the recorder exiting at all
  while it is supposed to record, and a controller or detector exiting 0 while the plant is
  still running more than :data:`EARLY_EXIT_GRACE_S` later (they exit 0 at the end of a run, a
  moment before the plant). :func:`log_tail` gives the last lines of its log for the console.
* :meth:`Supervisor.stop` stops in order: the loop nodes together (SIGINT, then SIGTERM, then
  SIGKILL: :func:`stop_sequence`, the waits in one place), the recorder last, so that it
  records the end of the run. :func:`stop_processes` stops Popen objects the same way (tests).
* A composed child (:meth:`Supervisor.start_composed`) hosts several nodes in one process
  (``hydro_ftc.ros.host``); it stands under each hosted node's name in ``children``. It exits
  0 only once its loop nodes ended their run (or it was stopped), else with the code of the
  node that failed, named by the host's ``HYDRO_FTC_NODE_EXIT`` line (:func:`hosted_exits`).
"""
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from ..core.params import NODE_DEFAULTS
from ..core.realtime import die_with_parent, try_sched_fifo
from .cpu_placement import LOOP_NODES
from .run_record import NODE_SUMMARY_TAG, SUMMARY_TAG, tagged_lines_from_log

GRACE_S = 5.0
RECORDER_GRACE_S = 20.0
# How every node process is stopped - by ``hydro-ftc run`` (:meth:`Supervisor.stop`) and by the
# graph tests (:func:`stop_processes`): SIGINT (a node's Ctrl-C: it ends its spin and destroys
# its participant, so Fast DDS removes its shared-memory files and its peers drop it at once),
# a wait of ``grace`` (default GRACE_S), then SIGTERM and a wait of TERM_WAIT_S, then SIGKILL
# (the last resort: a SIGKILLed participant leaves /dev/shm/fastrtps_* behind and its peers
# keep it until its lease expires) and a wait of KILL_WAIT_S. Each signal goes to the child's
# process group, followed by SIGCONT (a stopped process acts on it).
TERM_WAIT_S = 2.0
KILL_WAIT_S = 2.0
EARLY_EXIT_GRACE_S = 3.0


def child_setup(cpus: Sequence[int] | None = None, fifo: bool = False,
                parent_pid: int | None = None) -> Callable[[], None]:
    """``preexec_fn`` of a child: parent-death signal, CPU affinity (a set), recorder FIFO.

    Runs in the forked child before ``exec``. ``PR_SET_PDEATHSIG`` survives the exec of the
    Python interpreter; if the launcher died between fork and prctl the child kills itself.
    The recorder's FIFO: the nodes' default priority, if permitted (else unchanged).
    """
    priority = NODE_DEFAULTS['rt_priority']
    parent = os.getpid() if parent_pid is None else parent_pid

    def setup() -> None:
        die_with_parent(parent, signal.SIGTERM)
        if cpus:
            os.sched_setaffinity(0, cpus)
        if fifo:
            try_sched_fifo(priority)
    return setup


def log_tail(path: str | os.PathLike[str], lines: int = 12) -> str:
    """The last ``lines`` non-empty lines of a log file ('' if unreadable)."""
    try:
        with open(path, 'rb') as stream:
            stream.seek(0, os.SEEK_END)
            size = stream.tell()
            stream.seek(max(0, size - 16384))
            text = stream.read().decode('utf-8', errors='replace')
    except OSError:
        return ''
    return '\n'.join([ln for ln in text.splitlines() if ln.strip()][-lines:])


TEARDOWN_HUNG_EXIT_CODE = 1
"""The exit code of a node that ended itself because its teardown outlasted its limit
(``hydro_ftc.ros.spin.EXIT_TEARDOWN_HUNG``: faulthandler's watchdog exits with 1)."""
SUMMARY_TAGS = {'plant': SUMMARY_TAG, 'controller': NODE_SUMMARY_TAG,
                'detector': NODE_SUMMARY_TAG}
"""The line each loop node prints once its run is complete and its outputs are acknowledged."""


def teardown_hung(name: str, code: int | None, path: str | os.PathLike[str]) -> bool:
    """True if loop node ``name`` completed its run and then ended itself because its teardown
    hung: exit :data:`TEARDOWN_HUNG_EXIT_CODE`, its summary line in the log, and after it the
    dump of :func:`hydro_ftc.ros.spin.teardown`'s watchdog ("Timeout (...)!" and the stack,
    a frame ``in teardown`` among it). Its results are complete; only its DDS teardown (seen:
    Fast DDS 2.14 participant destruction spinning, docs/notes.md §4) did not end."""
    tag = SUMMARY_TAGS.get(name)
    if code != TEARDOWN_HUNG_EXIT_CODE or tag is None:
        return False
    try:
        text = Path(path).read_text(encoding='utf-8', errors='replace')
    except OSError:
        return False
    summary, dump = text.rfind(tag), text.rfind('Timeout (')
    return 0 <= summary < dump and ' in teardown' in text[dump:]


NODE_EXIT_TAG = 'HYDRO_FTC_NODE_EXIT '
"""The line a host process prints when one of its nodes ends (``hydro_ftc.ros.host``)."""


def hosted_exits(path: str | os.PathLike[str]) -> dict[str, int]:
    """``{node: code}`` of the ``HYDRO_FTC_NODE_EXIT`` lines in a host's log."""
    out = {}
    for value in tagged_lines_from_log(path, NODE_EXIT_TAG):
        if isinstance(value.get('node'), str) and isinstance(value.get('code'), int):
            out.setdefault(value['node'], value['code'])
    return out


def describe_exit(code: int | None) -> str:
    """'exit code 3', 'killed by SIGKILL', ... for a Popen-style return code."""
    if code is None:
        return 'running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class Child:
    """One node process in its own session."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_path: str | Path,
                 preexec_fn: Callable[[], None] | None = None, pass_fds: Sequence[int] = (),
                 hosts: Sequence[str] = ()) -> None:
        self.name = name
        self.hosts = tuple(hosts)
        """The nodes a composed child hosts (empty: the child is the node ``name``)."""
        self.cmd = cmd
        self.log_path = Path(log_path)
        self.log = open(log_path, 'wb')
        try:
            self.proc = subprocess.Popen(cmd, env=env, stdout=self.log,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                         start_new_session=True, preexec_fn=preexec_fn,
                                         pass_fds=tuple(pass_fds))
        except BaseException:
            self.log.close()
            raise
        self.pid = self.proc.pid
        self.t_start = time.monotonic()
        self.t_exit: float | None = None
        self.code = None
        self.stopping = False
        """True once the supervisor asked it to stop (its exit is then expected)."""
        self.teardown_hung = False
        """True once it exited after completing its run but with a hung teardown
        (:func:`teardown_hung`): a warning, not a failure."""
        self.cpu = None  # (user, sys) s at exit (wait4 rusage = /proc/<pid>/stat utime+stime)
        self.wall = None

    def poll(self) -> int | None:
        if self.code is None:
            try:
                pid, status, ru = os.wait4(self.pid, os.WNOHANG)
            except ChildProcessError:
                pid, status, ru = self.pid, 0, None
            if pid == self.pid:
                self.code = os.waitstatus_to_exitcode(status)
                self.proc.returncode = self.code
                self.cpu = (ru.ru_utime, ru.ru_stime) if ru else None
                self.t_exit = time.monotonic()
                self.wall = self.t_exit - self.t_start
                self.log.close()
                self.teardown_hung = teardown_hung(self.name, self.code, self.log_path)
        return self.code

    def node_codes(self) -> dict[str, int | None]:
        """``{node: exit code}`` of the nodes this child is (composed: each hosted node's own
        code as its host printed it, else the process's)."""
        if not self.hosts:
            return {self.name: self.code}
        exits = hosted_exits(self.log_path) if self.code is not None else {}
        return {n: exits.get(n, self.code) for n in self.hosts}

    def failed_node(self) -> str:
        """The node an unexpected exit is reported for: a composed child's first hosted node
        that ended with a non-zero code (its host's exit line), else the child's name."""
        exits = hosted_exits(self.log_path) if self.hosts else {}
        return next((n for n, c in exits.items() if c), self.name)

    def signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> int | None:
        deadline = time.monotonic() + timeout
        while self.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.code

    def record(self) -> dict[str, Any]:
        return {'pid': self.pid, 'cmd': self.cmd, 'exit_code': self.code,
                'exit': describe_exit(self.code), 'teardown_hung': self.teardown_hung,
                'log': str(self.log_path),
                'wall_s': self.wall,
                'cpu_user_s': self.cpu[0] if self.cpu else None,
                'cpu_sys_s': self.cpu[1] if self.cpu else None,
                'cpu_s': sum(self.cpu) if self.cpu else None}


class Failure:
    """An unexpected exit: which node, how, and the end of its log."""

    def __init__(self, child: Child, reason: str) -> None:
        self.node = child.failed_node()
        self.code = child.node_codes().get(self.node, child.code)
        self.reason = reason
        self.log_path = child.log_path
        self.tail = log_tail(child.log_path)

    def text(self) -> str:
        head = f'{self.node} {self.reason} ({describe_exit(self.code)}); log {self.log_path}'
        if not self.tail:
            return head
        return head + '\n' + '\n'.join(f'  | {ln}' for ln in self.tail.splitlines())

    def record(self) -> dict[str, Any]:
        return {'node': self.node, 'exit_code': self.code, 'reason': self.reason,
                'log': str(self.log_path), 'log_tail': self.tail.splitlines()}


def stop_sequence(grace: float = GRACE_S) -> tuple:
    """``((signal, wait s), ...)``: SIGINT + ``grace``, SIGTERM + TERM_WAIT_S, SIGKILL +
    KILL_WAIT_S - the one stop rule (see TERM_WAIT_S)."""
    return ((signal.SIGINT, grace), (signal.SIGTERM, TERM_WAIT_S),
            (signal.SIGKILL, KILL_WAIT_S))


def stop_group(children: Sequence[Any], grace: float) -> list:
    """Stop ``children`` (each with ``poll()``, ``signal(sig)`` and a ``stopping`` flag)
    together by :func:`stop_sequence`; returns the signals sent, in order."""
    children = list(dict.fromkeys(children))  # a composed child stands under several names
    for c in children:
        c.stopping = True
    sent = []
    for sig, wait in stop_sequence(grace):
        alive = [c for c in children if c.poll() is None]
        if not alive:
            break
        sent.append(sig)
        for c in alive:
            c.signal(sig)
            c.signal(signal.SIGCONT)
        deadline = time.monotonic() + wait
        while any(c.poll() is None for c in alive) and time.monotonic() < deadline:
            time.sleep(0.02)
    return sent


class StoppedProcess:
    """A ``subprocess.Popen`` as :func:`stop_group` stops it: signals to its process group
    (``group``: it was started with ``start_new_session=True``) or to the process alone."""

    def __init__(self, proc: subprocess.Popen, group: bool = True) -> None:
        self.proc, self.group, self.stopping = proc, group, False

    def poll(self) -> int | None:
        return self.proc.poll()

    def signal(self, sig: int) -> None:
        if self.proc.poll() is not None:
            return
        try:
            if self.group:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        except (ProcessLookupError, PermissionError):
            pass


def stop_processes(procs: Sequence[subprocess.Popen], grace: float = GRACE_S,
                   group: bool = True) -> list:
    """Stop ``procs`` (Popen objects; ``group``: each leads its own process group) by
    :func:`stop_sequence`, reaped; returns the signals that were needed, e.g.
    ``[SIGINT]``."""
    procs = [p for p in procs if p is not None]
    sent = stop_group([StoppedProcess(p, group) for p in procs], grace)
    for p in procs:
        try:
            p.wait(timeout=KILL_WAIT_S)
        except subprocess.TimeoutExpired:  # unkillable (D state): leave it to init
            pass
    return sent


class Supervisor:
    """The children of one run, started in order, watched, stopped in order."""

    def __init__(self, env: dict[str, str], log_dir: str | Path,
                 affinity: dict[str, Any] | None = None, fifo_recorder: bool = False,
                 pass_fds: Sequence[int] = ()) -> None:
        self.env = env
        self.pass_fds = tuple(pass_fds)  # e.g. the domain lease: held until the last child exits
        self.log_dir = Path(log_dir)
        self.affinity = affinity or {}
        self.fifo_recorder = fifo_recorder
        self.children = {}
        self.failure: Failure | None = None
        self._pid = os.getpid()

    def start(self, name: str, cmd: list[str]) -> Child:
        preexec = child_setup(self.affinity.get(name),
                              fifo=self.fifo_recorder and name == 'recorder',
                              parent_pid=self._pid)
        self.children[name] = Child(name, cmd, self.env, self.log_dir / f'{name}.log',
                                    preexec, pass_fds=self.pass_fds)
        return self.children[name]

    def start_composed(self, names: Sequence[str], cmd: list[str]) -> Child:
        """One process hosting the nodes ``names`` (log ``graph.log``), on the union of their
        CPU sets; registered under each name."""
        cpus = set().union(*(self.affinity.get(n) or set() for n in names))
        preexec = child_setup(sorted(cpus) or None, parent_pid=self._pid)
        child = Child('graph', cmd, self.env, self.log_dir / 'graph.log', preexec,
                      pass_fds=self.pass_fds, hosts=names)
        for name in names:
            self.children[name] = child
        return child

    def processes(self) -> list[Child]:
        """Each child process once (a composed one stands under several names)."""
        return list(dict.fromkeys(self.children.values()))

    def loop_children(self) -> list[Child]:
        return [self.children[n] for n in LOOP_NODES if n in self.children]

    def check(self) -> Failure | None:
        """The first unexpected exit since the start (a :class:`Failure`), else None."""
        if self.failure is not None:
            return self.failure
        plant = self.children.get('plant')
        plant_running = plant is not None and plant.poll() is None
        now = time.monotonic()
        for c in self.processes():
            code = c.poll()
            if code is None or c.stopping or c.teardown_hung:
                continue
            if code != 0:
                reason = 'failed' if code > 0 else 'died'
            elif c.hosts:  # a host exits 0 only once its loop nodes ended (or if stopped)
                continue
            elif c.name == 'recorder':
                reason = 'stopped recording before the end of the run'
            elif (c.name != 'plant' and plant_running and c.t_exit is not None
                  and now - c.t_exit > EARLY_EXIT_GRACE_S):
                reason = 'exited before the end of the run'
            else:
                continue
            self.failure = Failure(c, reason)
            return self.failure
        return None

    def fail(self, name: str, reason: str) -> Failure:
        """Record that child ``name``, still running, failed for ``reason`` (e.g. a recorder
        that never joined the graph); :meth:`check` returns it from now on."""
        if self.failure is None:
            self.failure = Failure(self.children[name], reason)
        return self.failure

    def stop(self, grace: float = GRACE_S, recorder_grace: float = RECORDER_GRACE_S) -> None:
        """Stop everything still running: loop nodes together, then the recorder (a composed
        process hosting the recorder gets the recorder's grace: it closes the bag last)."""
        recorder = self.children.get('recorder')
        stop_group([c for c in self.loop_children() if c is not recorder], grace)
        if recorder is not None:
            stop_group([recorder], recorder_grace)
        stop_group(list(self.children.values()), 1.0)

    def codes(self) -> dict[str, int | None]:
        """``{node: exit code}`` (a composed child's nodes each with its own)."""
        out = {}
        for c in self.processes():
            out.update(c.node_codes())
        return {n: out[n] for n in self.children}

    def clean_exits(self) -> bool:
        """Every child exited 0, or completed its run and ended itself after a hung teardown
        (:func:`teardown_hung`, reported by :meth:`teardown_warnings`)."""
        return all(c.code == 0 or c.teardown_hung for c in self.processes())

    def teardown_warnings(self) -> list[str]:
        """One sentence per child whose teardown hung after its run was complete."""
        return [f'{c.name}: its teardown (destroying its DDS entities, shutting rclpy down) '
                f'hung after its end-of-run summary, so it ended itself (exit '
                f'{TEARDOWN_HUNG_EXIT_CODE}); its outputs had been acknowledged, the results '
                f'are complete; the stack it hung in ends {c.log_path}'
                for c in self.processes() if c.teardown_hung]

