"""Environment for every DDS process the project starts (no ROS import).

Two concerns, both settled *before* ``rclpy.init`` (Fast DDS reads its environment when the
participant is created, so ``os.environ`` set inside the process is enough - measured, see
docs/security.md):

* **Confinement** (DDS scope). By default (``HYDRO_FTC_DDS_SCOPE`` unset or ``local``) a
  process's participant binds every socket to 127.0.0.1 and sends its data to the other
  processes of this machine over UDP loopback: Fast DDS loads the profile
  ``hydro_ftc/dds/loopback.xml`` (``FASTRTPS_DEFAULT_PROFILES_FILE``; UDPv4 with
  interfaceWhiteList 127.0.0.1 + SHM (no port opened: the default unicast locators are UDP
  only), no builtin transports, unicast discovery to 127.0.0.1, a 100 ms heartbeat of every
  reliable writer) and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is
  ``SYSTEM_DEFAULT`` so that rmw_fastrtps adds no transport of its own (with ``LOCALHOST`` it
  adds a UDPv4 transport on every interface). A participant in another network namespace or
  on another host can neither discover nor reach the graph. A user's own Fast DDS profile is
  respected (not overridden, one warning). ``HYDRO_FTC_DDS_SCOPE=network`` is the explicit
  opt-in for multi-host graphs: the DDS defaults are left alone.
  :func:`confine_current_process` applies it to this process (any node ``main``, so that
  ``ros2 run`` / ``ros2 launch`` are confined too); :func:`graph_environment` returns it for
  child processes.

* **Domain identity.** A run's private ``ROS_DOMAIN_ID`` comes from :func:`allocate_domain`: an
  ``flock``-ed lock file per id under a machine-wide directory (``/tmp/hydro_ftc-domains``,
  ``HYDRO_FTC_DOMAIN_LOCK_DIR``), held for the run's lifetime by the returned
  :class:`DomainLease`; ids are tried least recently taken first (random among equals),
  skipping 0, the user's exported ``ROS_DOMAIN_ID`` and ids whose discovery ports are already
  bound on this machine (a DDS process not using the locks). The lock goes with the process: a
  dead holder's lock is free. A ``ROS_DOMAIN_ID`` the user set is always kept.

* **Shared-memory leftovers.** A participant killed by SIGKILL leaves its Fast DDS segments
  and ports in ``/dev/shm``; :func:`stale_shm_files` finds those no living process holds (the
  rule of Fast DDS's own ``fastdds shm clean``) and :func:`clean_stale_shm` removes them.
"""
import errno
import fcntl
import os
import random
import re
import sys
import time
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Set
from pathlib import Path

SCOPE_VAR = 'HYDRO_FTC_DDS_SCOPE'
SCOPES = ('local', 'network')
PROFILE_VAR = 'FASTRTPS_DEFAULT_PROFILES_FILE'  # the name Fast DDS 2.x reads
# Fast DDS 3.x reads this name; 2.14 ignores it, but a user who set it means a profile of theirs
USER_PROFILE_VARS = (PROFILE_VAR, 'FASTDDS_DEFAULT_PROFILES_FILE')
RANGE_VAR = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
MARK_VAR = 'HYDRO_FTC_DDS_PROFILE'  # = the profile path hydro_ftc applied (children recognise it)
NOTED_VAR = 'HYDRO_FTC_DDS_NOTED'  # set in children's environment: the parent already warned
LOOPBACK_PROFILE = Path(__file__).resolve().parent / 'dds' / 'loopback.xml'
FASTRTPS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')

DOMAIN_IDS = range(1, 102)  # 1..101: valid for any participant count on Linux; 0 = ROS default
LOCK_DIR_VAR = 'HYDRO_FTC_DOMAIN_LOCK_DIR'
DEFAULT_LOCK_DIR = '/tmp/hydro_ftc-domains'

_noted = set()


class Confinement:
    """What :func:`confinement_settings` decided: ``mode`` is ``loopback`` (the project's
    profile), ``user-profile``, ``other-rmw``, ``network`` or ``off``; ``env`` the variables to
    set (value None: remove); ``notes`` the warnings for the user."""

    def __init__(self, mode, env, notes):
        self.mode, self.env, self.notes = mode, env, notes

    @property
    def confined(self) -> bool:
        return self.mode in ('loopback', 'off')

    def __repr__(self):
        return f'Confinement(mode={self.mode!r}, env={self.env!r})'


def dds_scope(env: Optional[Mapping[str, str]] = None) -> str:
    """``local`` (default) or ``network`` from ``HYDRO_FTC_DDS_SCOPE``; anything else: local."""
    env = os.environ if env is None else env
    value = env.get(SCOPE_VAR, '').strip().lower()
    return 'network' if value == 'network' else 'local'


def confinement_settings(env: Optional[Mapping[str, str]] = None,
                         cwd: Optional[str] = None) -> 'Confinement':
    """Decide the DDS variables for one process from ``env`` (default ``os.environ``)."""
    env = os.environ if env is None else env
    raw_scope = env.get(SCOPE_VAR, '').strip().lower()
    notes = []
    if raw_scope not in ('',) + SCOPES:
        notes.append(f'{SCOPE_VAR}={env[SCOPE_VAR]!r} is not one of {"/".join(SCOPES)}: '
                     'using local')
    ours = str(LOOPBACK_PROFILE)
    inherited_ours = env.get(PROFILE_VAR) == ours or (
        env.get(MARK_VAR) and env.get(PROFILE_VAR) == env.get(MARK_VAR))
    out: Dict[str, Optional[str]]
    if dds_scope(env) == 'network':
        out = {}
        if inherited_ours:  # a parent confined us, the user opted out for this process
            out = {PROFILE_VAR: None, MARK_VAR: None}
            if env.get(RANGE_VAR) == 'SYSTEM_DEFAULT':
                out[RANGE_VAR] = None
        notes.append(f'{SCOPE_VAR}=network: DDS defaults, the graph is reachable from the '
                     'network (use ROS_DOMAIN_ID / SROS2 to control who joins)')
        return Confinement('network', out, notes)
    rmw = env.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if rmw not in FASTRTPS_RMWS:
        out = {} if env.get(RANGE_VAR) else {RANGE_VAR: 'LOCALHOST'}
        notes.append(f'RMW_IMPLEMENTATION={rmw}: only {RANGE_VAR}=LOCALHOST is applied; its '
                     'sockets are not confined to loopback by hydro_ftc')
        return Confinement('other-rmw', out, notes)
    user = [f'{k}={env[k]}' for k in USER_PROFILE_VARS
            if env.get(k) and not (k == PROFILE_VAR and inherited_ours)]
    default_file = Path(cwd or os.getcwd()) / 'DEFAULT_FASTRTPS_PROFILES.xml'
    if env.get('SKIP_DEFAULT_XML_FILE') != '1' and default_file.is_file():
        user.append(str(default_file))
    if user:
        out = {} if env.get(RANGE_VAR) else {RANGE_VAR: 'LOCALHOST'}
        notes.append(f'your Fast DDS profile is used ({", ".join(user)}): hydro_ftc does not '
                     'confine DDS to this machine; that is up to the profile')
        return Confinement('user-profile', out, notes)
    rng = env.get(RANGE_VAR, '')
    if rng == 'OFF':
        return Confinement('off', {}, notes)
    if rng == 'SUBNET':
        notes.append(f'{RANGE_VAR}=SUBNET ignored: hydro_ftc keeps DDS on this machine '
                     f'(set {SCOPE_VAR}=network for a multi-host graph)')
    if env.get('ROS_STATIC_PEERS'):
        notes.append('ROS_STATIC_PEERS cannot be reached: hydro_ftc keeps DDS on 127.0.0.1 '
                     f'(set {SCOPE_VAR}=network for a multi-host graph)')
    out = {PROFILE_VAR: ours, MARK_VAR: ours, RANGE_VAR: 'SYSTEM_DEFAULT'}
    return Confinement('loopback', out, notes)


def _apply(env, settings):
    for key, value in settings.env.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def _warn(notes, env):
    if env.get(NOTED_VAR) == '1':
        return
    for note in notes:
        if note not in _noted:
            _noted.add(note)
            print(f'hydro_ftc: {note}', file=sys.stderr, flush=True)


def confine_current_process() -> 'Confinement':
    """Set this process's DDS environment for the scope (call before ``rclpy.init``).

    Returns the :class:`Confinement`. Leaves ``ROS_DOMAIN_ID`` alone. Warns once per process
    (on stderr) about a user profile, an ignored SUBNET range, the network opt-in, ...; and if
    rclpy is already initialised (too late: the participant exists).
    """
    settings = confinement_settings(os.environ)
    _warn(settings.notes, os.environ)
    rclpy = sys.modules.get('rclpy')
    if rclpy is not None and getattr(rclpy, 'ok', lambda: False)():
        _warn(['confine_current_process() after rclpy.init: the participant already exists '
               'and keeps its sockets'], {})
    _apply(os.environ, settings)
    return settings


def graph_environment(base: Optional[Mapping[str, str]] = None, domain_id: Optional[int] = None,
                      lease: Optional['DomainLease'] = None) -> Dict[str, str]:
    """Return a copy of ``base`` (default ``os.environ``) ready for a hydro_ftc DDS process.

    The DDS scope variables of :func:`confinement_settings`; ``ROS_DOMAIN_ID`` kept if set, else
    ``lease.domain_id``, ``domain_id``, or (neither given) a random id of 1..101 that is not
    locked by another run and whose discovery ports are free right now (not reserved: hold a
    :func:`allocate_domain` lease for that).

    With ``base=None`` the caller builds the graph's environment from its own, i.e. it joins
    that graph (a supervisor with a watcher node): :func:`confine_current_process` is applied
    to the caller too, so that copying only some keys into ``os.environ`` cannot leave the
    caller with ``SYSTEM_DEFAULT`` discovery and no profile (= every interface, multicast).
    """
    if base is None:
        confine_current_process()
    env = dict(os.environ if base is None else base)
    settings = confinement_settings(env)
    _warn(settings.notes, env)
    _apply(env, settings)
    env[NOTED_VAR] = '1'
    if 'ROS_DOMAIN_ID' not in env:
        if lease is not None:
            domain_id = lease.domain_id
        env['ROS_DOMAIN_ID'] = str(domain_id if domain_id is not None else pick_domain())
    return env


GRAPH_ENV_KEYS = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', PROFILE_VAR, MARK_VAR)


def apply_to_current_process(domain_id: Optional[int] = None) -> Dict[str, str]:
    """:func:`confine_current_process` and the ``ROS_DOMAIN_ID`` of :func:`graph_environment`
    in ``os.environ`` (before rclpy.init); returns the environment."""
    confine_current_process()
    env = graph_environment(domain_id=domain_id)
    for key in GRAPH_ENV_KEYS:
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    return env


# ---------------------------------------------------------------------------- domain ids

def domain_ports(domain_id: int, participants: int = 32) -> Set[int]:
    """UDP ports of a domain's discovery: multicast (7400 + 250 d) and the unicast
    metatraffic/user ports of participants 0..participants-1 (RTPS default port mapping)."""
    base = 7400 + 250 * domain_id
    ports = {base, base + 1}
    for i in range(participants):
        ports.update((base + 10 + 2 * i, base + 11 + 2 * i))
    return ports


def bound_udp_ports() -> Set[int]:
    """Local UDP ports bound in this network namespace (/proc/net/udp{,6})."""
    ports = set()
    for name in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(name) as fh:
                next(fh, None)
                for line in fh:
                    fields = line.split()
                    if len(fields) > 1:
                        ports.add(int(fields[1].rsplit(':', 1)[1], 16))
        except (OSError, ValueError, IndexError):
            continue
    return ports


def domain_in_use(domain_id: int, bound: Optional[Iterable[int]] = None) -> bool:
    """True if a discovery port of ``domain_id`` is bound on this machine (any DDS process)."""
    bound = bound_udp_ports() if bound is None else bound
    return not domain_ports(domain_id).isdisjoint(bound)


def lock_dir(path=None):
    """The machine-wide lock directory (created mode 1777, like /tmp, for every user)."""
    path = Path(path or os.environ.get(LOCK_DIR_VAR) or DEFAULT_LOCK_DIR)
    if not path.is_dir():
        try:
            path.mkdir(parents=True, mode=0o1777)
            os.chmod(path, 0o1777)
        except FileExistsError:
            pass
    return path


class DomainLease:
    """A ROS domain id reserved on this machine while the lease's lock file is held.

    ``fd`` is close-on-exec (not inherited by default): the reservation ends when the holder
    closes it or dies. To keep the id reserved until the last child exits too, pass
    ``pass_fds=[lease.fd]`` to ``subprocess.Popen`` (the flock belongs to the shared open file
    description: it is gone only when every copy of the fd is closed). A context manager;
    :meth:`release` (close the fd) is idempotent.
    """

    def __init__(self, domain_id, path, fd):
        self.domain_id, self.path, self.fd = domain_id, path, fd

    def release(self) -> None:
        if self.fd is not None:
            # close, not LOCK_UN: a child holding a dup of the fd (pass_fds) keeps the lock
            os.close(self.fd)
            self.fd = None

    @property
    def held(self) -> bool:
        return self.fd is not None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def __del__(self):
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __repr__(self):
        return f'DomainLease({self.domain_id}, {str(self.path)!r}, held={self.held})'


def _try_lock(path):
    """Open + flock(LOCK_EX|LOCK_NB) ``path``; the fd or None if another process holds it."""
    flags = os.O_RDWR | os.O_CREAT | getattr(os, 'O_NOFOLLOW', 0) | os.O_CLOEXEC
    try:
        fd = os.open(path, flags, 0o666)
    except PermissionError:  # another user's file: a read-only fd can hold an flock too
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_NOFOLLOW', 0) | os.O_CLOEXEC)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    try:
        os.fchmod(fd, 0o666)
    except OSError:
        pass
    try:  # who holds it, for humans (the lock itself is the flock, not the contents)
        os.ftruncate(fd, 0)
        os.write(fd, f'{os.getpid()} {time.time():.0f} {" ".join(sys.argv)[:200]}\n'.encode())
    except OSError:
        pass
    return fd


def _user_domain(env):
    try:
        return int(env.get('ROS_DOMAIN_ID', ''))
    except ValueError:
        return None


def last_taken(directory: Path) -> Dict[int, float]:
    """``{domain id: when its lock was last taken}`` (the lock file's mtime, s since the epoch;
    :func:`_try_lock` rewrites the file on every take) for the ids with a lock file."""
    out = {}
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return out
    for entry in entries:
        name = entry.name
        if name.startswith('domain-') and name.endswith('.lock'):
            try:
                out[int(name[len('domain-'):-len('.lock')])] = entry.stat().st_mtime
            except (ValueError, OSError):
                continue
    return out


def least_recently_used_first(ids: Iterable[int], taken_at: Mapping[int, float],
                              rng: Any = None) -> list:
    """``ids`` in the order to try them: never taken first, then by the time each was last
    taken (oldest first); ties in random order (``rng.shuffle``).

    So a domain id is taken again only once every other free one was taken since (per lock
    directory, i.e. machine-wide): a participant of a test that just ended - or a SIGKILLed
    process's shared-memory port of that domain (Fast DDS 2.14: eProsima/Fast-DDS#5053,
    #5469) - is never met by the next test's graph. Random order alone reused an id within a
    few tests (101 ids: ~even odds after 12 allocations)."""
    ids = list(ids)
    (rng or random).shuffle(ids)
    return sorted(ids, key=lambda d: taken_at.get(d, float('-inf')))  # stable: ties shuffled


def allocate_domain(lock_path: Optional[str] = None, candidates: Optional[Iterable[int]] = None,
                    avoid: Iterable[int] = (), rng: Any = None,
                    check_ports: bool = True) -> 'DomainLease':
    """Reserve a free ROS domain id on this machine; returns a held :class:`DomainLease`.

    Tries ``candidates`` (default 1..101) least recently taken first
    (:func:`least_recently_used_first`, random among equals), skipping ``avoid``, the user's
    exported ``ROS_DOMAIN_ID``, ids locked by another live process and (``check_ports``) ids
    whose discovery ports are bound. Raises RuntimeError if none is free.
    """
    directory = lock_dir(lock_path)
    ids = least_recently_used_first(DOMAIN_IDS if candidates is None else candidates,
                                    last_taken(directory), rng or random.SystemRandom())
    skip = set(avoid)
    user = _user_domain(os.environ)
    if user is not None:
        skip.add(user)
    bound = bound_udp_ports() if check_ports else set()
    for domain_id in ids:
        if domain_id in skip or (check_ports and domain_in_use(domain_id, bound)):
            continue
        path = directory / f'domain-{domain_id}.lock'
        fd = _try_lock(path)
        if fd is not None:
            return DomainLease(domain_id, path, fd)
    raise RuntimeError(f'no free ROS domain id among {len(ids)} candidates '
                       f'(locks in {directory}); set ROS_DOMAIN_ID yourself')


def domain_locked(domain_id: int, lock_path: Optional[str] = None) -> bool:
    """True if a live process holds the lock of ``domain_id`` (probe: lock and release)."""
    path = lock_dir(lock_path) / f'domain-{domain_id}.lock'
    if not path.exists():
        return False
    fd = _try_lock(path)
    if fd is None:
        return True
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    return False


def pick_domain(rng: Any = None) -> int:
    """A random id of 1..101 free right now (not locked, ports unbound, not the user's); no
    reservation. Falls back to any id if every one looks busy."""
    ids = list(DOMAIN_IDS)
    (rng or random).shuffle(ids)
    bound = bound_udp_ports()
    user = _user_domain(os.environ)
    for domain_id in ids:
        if domain_id != user and not domain_in_use(domain_id, bound):
            try:
                if not domain_locked(domain_id):
                    return domain_id
            except OSError:
                return domain_id
    return ids[0]


_process_lease = None


def reserve_process_domain() -> int:
    """For test sessions / tools: unless ``ROS_DOMAIN_ID`` is set, allocate a domain, hold it
    until this process exits and export it in ``os.environ``; returns the id in effect."""
    global _process_lease
    if 'ROS_DOMAIN_ID' not in os.environ:
        _process_lease = allocate_domain()
        os.environ['ROS_DOMAIN_ID'] = str(_process_lease.domain_id)
    return int(os.environ['ROS_DOMAIN_ID'])


# ------------------------------------------------------------ shared-memory leftovers

SHM_DIR = '/dev/shm'
SHM_LOCK_SUFFIXES = ('_el', '_sl')  # Fast DDS: exclusive / shared lock file of a segment, port
_SHM_SEGMENT = re.compile(r'^fastrtps_[0-9a-z]{16}$')
_SHM_PORT = re.compile(r'^fastrtps_port\d{1,5}$')


def stale_shm_files(names: Iterable[str], held: Callable[[str], bool]) -> List[str]:
    """The Fast DDS shared-memory files among ``names`` (one directory's entries) that belong
    to no living process, to be removed; ``held(lock_name)`` says whether a process holds the
    lock file ``lock_name``.

    The rule of Fast DDS 2.14's own ``fastdds shm clean`` (tools/fastdds/shm/clean.py): every
    segment ``fastrtps_<16 chars>`` and every port ``fastrtps_port<N>`` has lock files (``_el``,
    ports also ``_sl``) that its users hold (flock) while they live; a segment or port none of
    whose lock files is held is a leftover of dead processes (SIGKILL: no destructor ran) -
    its lock files, the segment itself and, for a port, its mutex ``sem.fastrtps_port<N>_mutex``
    go. Stricter than that tool in one point: a port is stale only if *none* of its lock files
    is held (the tool removes it when one of them is free). A segment or port without any lock
    file is left alone (as by the tool: nothing says whose it is).
    """
    present = set(names)
    locks: Dict[str, List[str]] = {}
    for name in present:
        for suffix in SHM_LOCK_SUFFIXES:
            base = name[:-len(suffix)]
            if name.endswith(suffix) and (_SHM_SEGMENT.match(base) or _SHM_PORT.match(base)):
                locks.setdefault(base, []).append(name)
    out: List[str] = []
    for base in sorted(locks):
        if any(held(lock) for lock in locks[base]):
            continue
        files = sorted(locks[base]) + [base]
        if _SHM_PORT.match(base):
            files.append(f'sem.{base}_mutex')
        out.extend(f for f in files if f in present)
    return out


def shm_lock_held(path: str, min_age_s: float = 0.0) -> bool:
    """True if a process holds ``path`` (an exclusive ``flock`` of ours would block), it was
    modified less than ``min_age_s`` ago (a participant may be creating it right now) or it
    cannot be examined."""
    try:
        if min_age_s > 0 and time.time() - os.stat(path).st_mtime < min_age_s:
            return True
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_NOFOLLOW', 0) | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # (closing releases our probe lock)
    return False


def clean_stale_shm(shm_dir: str = SHM_DIR, min_age_s: float = 5.0) -> List[str]:
    """Remove the Fast DDS shared-memory files of dead processes from ``shm_dir``
    (:func:`stale_shm_files`; lock files younger than ``min_age_s`` count as held); returns
    the names removed (a file another user owns, or already gone, is skipped)."""
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return []
    removed = []
    for name in stale_shm_files(names, lambda lock: shm_lock_held(
            os.path.join(shm_dir, lock), min_age_s)):
        try:
            os.unlink(os.path.join(shm_dir, name))
            removed.append(name)
        except OSError:
            continue
    return removed


def find_run_domains(lock_path: str | None = None) -> list:
    """``[(domain_id, pid, start time (epoch s), command line)]`` of the domain leases held
    right now by ``hydro-ftc run`` processes on this machine (newest first): the lock files
    of :func:`allocate_domain` that a live process holds and whose holder
    line names a ``run`` command (test sessions and tools reserving a domain are left out)."""
    out = []
    try:
        files = sorted(lock_dir(lock_path).glob('domain-*.lock'))
    except OSError:
        return out
    for path in files:
        try:
            domain = int(path.stem.split('-', 1)[1])
            text = path.read_text(errors='replace').strip()
            if not text or not domain_locked(domain, lock_path):
                continue
        except (OSError, ValueError):
            continue
        parts = text.split(' ', 2)
        cmd = parts[2] if len(parts) > 2 else ''
        words = cmd.split()
        if 'run' not in words or 'pytest' in cmd:
            continue
        try:
            pid, started = int(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            pid, started = None, 0.0
        out.append((domain, pid, started, cmd))
    out.sort(key=lambda r: -r[2])
    return out


def choose_domain(args: Any, env: Mapping[str, str] | None = None, lock_path: str | None = None
                  ) -> tuple[int, str]:
    """``(domain id, how it was found)`` of ``hydro-ftc monitor`` (and ``hydro-ftc param``,
    ``fault``, ``flag``): ``args.domain_id``, else ``args.run`` (the ``domain_id`` of its
    run.json), else ``ROS_DOMAIN_ID``, else the newest :func:`find_run_domains`, else 0."""
    from .core.loader import load_json
    env = os.environ if env is None else env
    if args.domain_id is not None:
        return args.domain_id, '--domain-id'
    if getattr(args, 'run', None):
        path = os.path.join(args.run, 'run.json')
        try:
            return int(load_json(path, 'run record')['domain_id']), f'{path} (domain_id)'
        except (ValueError, KeyError, TypeError) as exc:   # InputError: one line naming it
            raise SystemExit(f'hydro-ftc monitor: --run {args.run}: no domain_id in {path} '
                             f'({exc})') from None
    if env.get('ROS_DOMAIN_ID', '').strip():
        return int(env['ROS_DOMAIN_ID']), 'ROS_DOMAIN_ID'
    runs = find_run_domains(lock_path)
    if runs:
        domain, pid, _, cmd = runs[0]
        how = f'the domain lease of pid {pid}: {cmd}'
        if len(runs) > 1:
            how += ('; other runs now: ' + ', '.join(f'domain {d} (pid {p})'
                                                     for d, p, _, _ in runs[1:])
                    + ' - pick one with --domain-id')
        return domain, how
    return 0, 'the ROS default (no hydro-ftc run holds a domain on this machine)'
