"""Engines: where a batch's runs execute. Both take a task (a run's plain data), run
`task.execute` in a worker process and report back, as they finish, `Done(task_id,
record)` or `Lost(task_id, why)` (the worker died: killed, out of memory, its node gone).

- `LocalEngine`: `jobs` worker processes of this machine, started with `spawn` (Drake is not
  fork-safe), one run at a time each, reused from run to run. A worker that dies is seen by
  its process sentinel; its run is reported lost and a fresh worker takes the next.
- `RayEngine`: Ray tasks (one CPU each) on a cluster (`address`: "auto" or HOST:PORT) or on a
  local Ray instance started for the batch, loopback only. Ray retries a task whose worker
  died (max_retries=LOST_WORKER_RETRIES); what it gives up on is reported lost.

Both start with their workers ready: `start(tasks)` starts as many workers as the batch can
use (jobs, or fewer for fewer runs; on Ray no more than the CPUs free then) and returns once
each has imported what a run needs (task.warm_up), or after WARM_UP_TIMEOUT_S; a batch's
clock starts then, so its throughput is the workers' and not their start-up's (bench e2e's
scaling_2_workers). A worker started later, to replace a lost one, starts cold.

Both start their workers with jemalloc preloaded where the machine has it (batch.allocator:
a run's figures are the same, its plant steps faster); Ray only on the local instance it
starts itself.

Every wait is bounded: poll(timeout) returns after at most `timeout` seconds.
"""

import dataclasses as dc
import os
import signal
import socket
import time

from rearrange_drake.batch.allocator import CLUSTERS_OWN, Allocator, worker_allocator
from rearrange_drake.batch.runs import BatchError

# Retries of a run whose worker was lost, on top of --retries (which count exceptions): the
# local engine requeues it this often, Ray's own max_retries for system failures is this.
LOST_WORKER_RETRIES = 3
# Single-threaded numerics in every worker, as Ray gives a one-CPU task (OMP_NUM_THREADS=1
# where unset, which OpenBLAS reads too): one run per core, and the same floating-point sums
# on either engine (test_batch: test_both_engines_give_the_same_figures).
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
STOP_GRACE_S = 10.0  # a worker told to stop is killed after this long
WARM_UP_TIMEOUT_S = 120.0  # start waits this long at most for its workers to be ready
WARM_UP_HOLD_S = 0.2  # a Ray warm-up task lasts this long at least (RayEngine._warm_up)
READY = "ready"  # a local worker's first message: (READY, its id) once warm_up is done
CONNECT_TIMEOUT_S = 5.0  # a Ray address that does not answer a TCP connect in this long is bad


@dc.dataclass(frozen=True)
class Done:
    task_id: int
    record: dict


@dc.dataclass(frozen=True)
class Lost:
    task_id: int
    why: str
    final: bool  # the engine retried it already (Ray): the batch does not requeue it


def default_jobs() -> int:
    return os.cpu_count() or 1


# ---------------------------------------------------------------- local process pool

def _worker_main(conn) -> None:
    """A local worker: runs tasks from conn until told to stop (None) or conn closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the batch's to handle
    from rearrange_drake.batch.task import execute, warm_up, worker_id
    try:
        worker = warm_up()
    except Exception:  # noqa: BLE001 - each run raises it again, recorded with its traceback
        worker = worker_id()
    try:
        conn.send((READY, worker))
    except (BrokenPipeError, OSError):
        return
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        task_id, spec, running_dir = message
        conn.send((task_id, execute(spec, running_dir)))


class _Worker:
    def __init__(self, context, allocator: Allocator):
        import multiprocessing as mp
        self.conn, child = mp.Pipe()
        env = {**THREAD_ENV, **allocator.env()}
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)  # spawn copies this process's environment
        try:
            self.process = context.Process(target=_worker_main, args=(child,), daemon=True)
            self.process.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        self.task = None  # the task id it runs now
        self.ready = False  # its warm_up is done
        self.closed = False  # its end of the pipe closed: it has exited or is exiting

    def receive(self):
        """The result (task_id, record) the worker has sent, if one is waiting; None if none
        is. Its ready message is taken on the way."""
        try:
            while self.conn.poll():
                message = self.conn.recv()
                if message[0] == READY:
                    self.ready = True
                    continue
                return message
        except (EOFError, OSError):
            self.closed = True
        return None

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(STOP_GRACE_S)
        self.conn.close()


class LocalEngine:
    name = "local"

    def __init__(self, jobs: int = 0):
        import multiprocessing as mp
        self.jobs = jobs or default_jobs()
        self._context = mp.get_context("spawn")
        self._workers: list[_Worker] = []
        self.address = None
        self.allocator = worker_allocator()  # what its workers preload (batch.allocator)

    def start(self, tasks: int | None = None) -> None:
        """Starts min(jobs, tasks) workers and waits until each is ready (module docstring);
        one not ready by WARM_UP_TIMEOUT_S gets its first run all the same (it runs once the
        worker is), and one that died meanwhile is replaced by the next submit."""
        n = self.jobs if tasks is None else max(0, min(self.jobs, tasks))
        while len(self._workers) < n:
            self._workers.append(_Worker(self._context, self.allocator))
        deadline = time.monotonic() + WARM_UP_TIMEOUT_S
        for w in self._workers:
            while not (w.ready or w.closed) and w.process.is_alive() \
                    and time.monotonic() < deadline:
                if w.conn.poll(min(deadline - time.monotonic(), 1.0)) and \
                        w.receive() is not None:
                    raise RuntimeError("a result from a worker given no task")  # a bug

    def _drop_dead_idle(self) -> None:
        """Forgets the workers with no task that have died (during their warm-up, or killed
        while idle): a run handed to one would come back lost for nothing."""
        for w in [w for w in self._workers if w.task is None
                  and (w.closed or not w.process.is_alive())]:
            w.kill()
            self._workers.remove(w)

    def submit(self, task_id: int, spec: dict, running_dir: str | None) -> None:
        self._drop_dead_idle()
        worker = next((w for w in self._workers if w.task is None), None)
        if worker is None:
            if len(self._workers) >= self.jobs:
                raise RuntimeError("more tasks submitted than jobs")  # the batch's own bug
            worker = _Worker(self._context, self.allocator)
            self._workers.append(worker)
        worker.task = task_id
        try:
            worker.conn.send((task_id, spec, running_dir))
        except (BrokenPipeError, OSError):
            pass  # it died already: poll reports the task lost

    def poll(self, timeout: float) -> list:
        from multiprocessing.connection import wait
        busy = [w for w in self._workers if w.task is not None]
        if not busy:
            time.sleep(min(timeout, 0.05))
            return []
        wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout)
        events = []
        for w in busy:
            message = w.receive()
            if message is not None:
                task_id, record = message
                w.task = None
                events.append(Done(task_id, record))
                continue
            if not w.process.is_alive():
                code = w.process.exitcode
                why = (f"worker {w.process.pid} was killed by signal {-code}" if code and code < 0
                       else f"worker {w.process.pid} exited with status {code}")
                events.append(Lost(w.task, why, final=False))
                w.task = None
                w.kill()
                self._workers.remove(w)
        return events

    def cancel(self, task_id: int) -> None:
        """Stops a task (past its time limit) by killing its worker; nothing is reported."""
        for w in list(self._workers):
            if w.task == task_id:
                w.kill()
                self._workers.remove(w)

    def shutdown(self) -> None:
        """Idle workers are told to stop; busy ones (a batch interrupted: their runs will
        run again on resume) are killed at once."""
        for w in self._workers:
            if w.task is not None:
                w.kill()
                continue
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for w in self._workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
            w.kill()
        self._workers = []


# ---------------------------------------------------------------- Ray

def _probe(address: str) -> None:
    """A TCP connect to HOST:PORT within CONNECT_TIMEOUT_S, since ray.init waits minutes on an
    address where nothing answers."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise BatchError(f"--address {address!r}: expected auto or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise BatchError(f"--address {address}: no Ray cluster answers there "
                         f"({e.strerror or e})") from None


def require_ray() -> None:
    """BatchError, before anything runs, where Ray is not installed."""
    import importlib.util
    if importlib.util.find_spec("ray") is None:
        raise BatchError("--engine ray: Ray is not installed "
                         "(pip install 'rearrange-drake[ray]')")


class RayEngine:
    name = "ray"

    def __init__(self, jobs: int = 0, address: str | None = None):
        self.jobs = jobs
        self.address = address or None
        self._refs = {}  # ObjectRef -> task id
        self._started_ray = False
        self._ray = None
        self.warmed: list[str] = []  # ids of the workers start made ready
        # What its workers preload: on the local instance it starts, the allocator's (set in
        # the job's runtime_env); a cluster's workers keep the environment it gives them.
        self.allocator = worker_allocator() if self.address is None else CLUSTERS_OWN

    def start(self, tasks: int | None = None) -> None:
        require_ray()
        import ray
        self._ray = ray
        options = dict(include_dashboard=False, log_to_driver=False,
                       configure_logging=False)
        if ray.is_initialized():
            # the caller's own connection (a test, a notebook): used as it is
            self.allocator = CLUSTERS_OWN
        elif self.address is None:
            from ray._private import ray_constants
            saved = ray_constants.ENABLE_RAY_CLUSTER
            # A local instance listens on loopback only: node IP 127.0.0.1, as Ray does where
            # clusters are off (RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0), not on every interface.
            ray_constants.ENABLE_RAY_CLUSTER = False
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # nothing leaves the machine
            try:
                env = self.allocator.env()
                ray.init(num_cpus=self.jobs or default_jobs(),
                         **({"runtime_env": {"env_vars": env}} if env else {}), **options)
            finally:
                ray_constants.ENABLE_RAY_CLUSTER = saved
            self._started_ray = True
        else:
            address = self.address
            if address == "auto":
                from ray._private.services import canonicalize_bootstrap_address
                try:
                    address = canonicalize_bootstrap_address("auto")
                except (ConnectionError, ValueError):
                    address = None
                if not address:
                    raise BatchError("--address auto: no Ray cluster runs on this machine "
                                     "(ray start --head, or give HOST:PORT)")
            _probe(address)
            ray.init(address=address, **options)
            self._started_ray = True
        if not self.jobs:
            self.jobs = max(1, int(ray.cluster_resources().get("CPU", 1)))
        from rearrange_drake.batch.task import execute
        self._remote = ray.remote(num_cpus=1, max_retries=LOST_WORKER_RETRIES)(execute)
        n = self.jobs if tasks is None else max(0, min(self.jobs, tasks))
        # Only as many as there are CPUs free now: on a busy cluster a warm-up waiting for one
        # would hold the batch back while free workers could run.
        self.warmed = self._warm_up(min(n, int(ray.available_resources().get("CPU", 0))))

    def _warm_up(self, n: int) -> list[str]:
        """task.warm_up as n tasks of one CPU each, at once, each lasting WARM_UP_HOLD_S at
        least (so that they take n workers: a warm worker's returns at once, and Ray could
        hand the next to the same worker): n workers ready to run, and a local instance's
        own daemons given that time to finish starting. Returns the ids of the workers that
        warmed up within WARM_UP_TIMEOUT_S; one that did not, or was lost, is left to the
        batch's runs (a worker Ray starts later, to replace a lost one, starts cold)."""
        ray = self._ray
        from rearrange_drake.batch.task import warm_up
        remote = ray.remote(num_cpus=1, max_retries=0)(warm_up)
        refs = [remote.remote(WARM_UP_HOLD_S) for _ in range(n)]
        ready, pending = ray.wait(refs, num_returns=len(refs), timeout=WARM_UP_TIMEOUT_S) \
            if refs else ([], [])
        for ref in pending:
            ray.cancel(ref, force=True)
        warmed = []
        for ref in ready:
            try:
                warmed.append(ray.get(ref, timeout=CONNECT_TIMEOUT_S))
            except ray.exceptions.RayError:
                pass
        return warmed

    def submit(self, task_id: int, spec: dict, running_dir: str | None) -> None:
        self._refs[self._remote.remote(spec, running_dir)] = task_id

    def poll(self, timeout: float) -> list:
        ray = self._ray
        if not self._refs:
            time.sleep(min(timeout, 0.05))
            return []
        # Back as soon as one run is done (a free worker is given its next run at once; with
        # num_returns=len(refs) a finished run waited out the timeout), with every other done.
        ready, pending = ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        if ready and pending:
            ready += ray.wait(pending, num_returns=len(pending), timeout=0)[0]
        events = []
        for ref in ready:
            task_id = self._refs.pop(ref)
            try:
                events.append(Done(task_id, ray.get(ref, timeout=CONNECT_TIMEOUT_S)))
            except ray.exceptions.GetTimeoutError:
                self._refs[ref] = task_id  # ready but not yet fetched: next poll
            except ray.exceptions.RayError as e:  # its worker or node lost, Ray's retries spent
                first = (str(e).strip().splitlines() or [""])[0]
                events.append(Lost(task_id, f"{type(e).__name__}: {first}", final=True))
        return events

    def cancel(self, task_id: int) -> None:
        for ref, t in list(self._refs.items()):
            if t == task_id:
                self._ray.cancel(ref, force=True)
                del self._refs[ref]

    def shutdown(self) -> None:
        if self._ray is None:
            return
        for ref in list(self._refs):
            self._ray.cancel(ref, force=True)
        self._refs = {}
        if self._started_ray:
            self._ray.shutdown()


ENGINES = ("local", "ray")


def make_engine(name: str, jobs: int = 0, address: str | None = None):
    if name == "local":
        if address:
            raise BatchError("--address: only with --engine ray")
        return LocalEngine(jobs)
    if name == "ray":
        require_ray()
        return RayEngine(jobs, address)
    raise BatchError(f"--engine: unknown engine {name!r} ({', '.join(ENGINES)})")
