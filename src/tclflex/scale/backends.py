"""Where the shards run: in this process, in local worker processes, or as Ray actors on a Ray cluster.

Every backend answers the same calls (``call(method, [args per shard])`` -> the shards' answers, in order),
and the coordinator talks to shards only through them, with the messages of :mod:`tclflex.scale.shard`.
A worker that dies or fails makes the call raise :class:`~tclflex.core.errors.BackendError` naming the worker and
what it was doing; the backend is then closed, and no result is returned.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing as mp
import os
import pickle
import traceback
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import BackendError, ConfigError
from tclflex.core.processes import die_with_parent
from tclflex.scale.shard import ScaleConfig, Shard
from tclflex.scale.synth import SyntheticDistrict

BACKENDS: tuple[str, ...] = ("local", "processes", "ray")


class Backend(Protocol):
    """A set of shards the coordinator can call."""

    name: str

    @property
    def n_shards(self) -> int: ...

    def call(self, method: str, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        """Call ``method(*args[k])`` on shard k for every k, in parallel where the backend can; answers in order."""
        ...

    def worker_pids(self) -> list[int]: ...

    def close(self) -> None: ...


def shard_indices(n_buildings: int, n_shards: int) -> list[NDArray[np.int64]]:
    """Contiguous, near-equal building ranges, one per shard."""
    if not 1 <= n_shards <= n_buildings:
        raise ConfigError(f"shards must be in 1..{n_buildings} (the buildings), got {n_shards}")
    return [np.asarray(a, dtype=np.int64) for a in np.array_split(np.arange(n_buildings), n_shards)]


def _set_threads(threads: int | None) -> None:
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(threads, int(numba.config.NUMBA_NUM_THREADS))))  # type: ignore[attr-defined]


class ShardServer:
    """A shard behind a call interface (what a worker process or a Ray actor holds)."""

    def __init__(self, part: SyntheticDistrict, config: ScaleConfig, n_classes: int, threads: int | None) -> None:
        _set_threads(threads)
        self.shard = Shard(part, config, n_classes)

    def pid(self) -> int:
        return os.getpid()

    def call(self, method: str, *args: Any) -> Any:
        if method.startswith("_") or not hasattr(self.shard, method):
            raise ConfigError(f"a shard has no method {method!r}")
        return getattr(self.shard, method)(*args)


class LocalBackend:
    """Every shard in this process, called one after the other."""

    name = "local"

    def __init__(self, parts: Sequence[SyntheticDistrict], config: ScaleConfig, n_classes: int) -> None:
        self._servers = [ShardServer(p, config, n_classes, None) for p in parts]

    @property
    def n_shards(self) -> int:
        return len(self._servers)

    def call(self, method: str, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        return [s.call(method, *a) for s, a in zip(self._servers, args, strict=True)]

    def worker_pids(self) -> list[int]:
        return [os.getpid()] * self.n_shards

    def close(self) -> None:
        self._servers = []


def _worker_main(
    conn: Connection, part: SyntheticDistrict, config: ScaleConfig, n_classes: int, threads: int | None
) -> None:
    die_with_parent()
    try:
        server = ShardServer(part, config, n_classes, threads)
        conn.send_bytes(pickle.dumps(("ok", os.getpid())))
    except Exception:
        conn.send_bytes(pickle.dumps(("error", traceback.format_exc())))
        return
    while True:
        try:
            method, args = pickle.loads(conn.recv_bytes())
        except (EOFError, OSError):
            return
        if method == "__close__":
            return
        try:
            answer: tuple[str, Any] = ("ok", server.call(method, *args))
        except Exception:
            answer = ("error", traceback.format_exc())
        conn.send_bytes(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))


class ProcessBackend:
    """One worker process per shard on this machine (started with ``spawn``), talking over pipes.

    ``threads_per_worker`` sets each worker's numba threads (the batched QP kernel); by default 1, so that the
    workers, not the threads, use the cores. ``bytes_down`` / ``bytes_up`` count the messages' pickled bytes.
    """

    name = "processes"

    def __init__(
        self,
        parts: Sequence[SyntheticDistrict],
        config: ScaleConfig,
        n_classes: int,
        threads_per_worker: int | None = 1,
    ) -> None:
        ctx = mp.get_context("spawn")
        self._procs: list[Any] = []
        self._conns: list[Connection] = []
        self.bytes_down = 0
        self.bytes_up = 0
        for part in parts:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker_main, args=(child, part, config, n_classes, threads_per_worker), daemon=True
            )
            proc.start()
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)
        self._pids = [int(self._receive(k, "start")) for k in range(len(parts))]

    @property
    def n_shards(self) -> int:
        return len(self._conns)

    def worker_pids(self) -> list[int]:
        return list(self._pids)

    def _fail(self, message: str) -> BackendError:
        self.close()
        return BackendError(message)

    def _receive(self, k: int, method: str) -> Any:
        try:
            data = self._conns[k].recv_bytes()
        except (EOFError, OSError):
            proc = self._procs[k]
            proc.join(timeout=2.0)
            raise self._fail(
                f"shard worker {k} (pid {proc.pid}) died (exit code {proc.exitcode}) during {method!r}; "
                "the run is abandoned and returns no result"
            ) from None
        self.bytes_up += len(data)
        status, value = pickle.loads(data)
        if status == "error":
            raise self._fail(f"shard worker {k} (pid {self._procs[k].pid}) failed in {method!r}:\n{value}")
        return value

    def call(self, method: str, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        if len(args) != self.n_shards:
            raise ConfigError(f"{len(args)} argument tuples for {self.n_shards} shards")
        for k, a in enumerate(args):
            payload = pickle.dumps((method, a), protocol=pickle.HIGHEST_PROTOCOL)
            self.bytes_down += len(payload)
            try:
                self._conns[k].send_bytes(payload)
            except (BrokenPipeError, OSError):
                return [self._receive(k, method)]  # raises: the worker is gone
        return [self._receive(k, method) for k in range(self.n_shards)]

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send_bytes(pickle.dumps(("__close__", ())))
        for proc in self._procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns:
            conn.close()
        self._procs, self._conns = [], []


class RayBackend:
    """One Ray actor per shard: on a local Ray started here (``num_cpus``), or on an existing cluster
    (``address``, e.g. ``auto`` or ``ray://host:10001``). Actors are not restarted: a dead one fails the run."""

    name = "ray"

    def __init__(
        self,
        parts: Sequence[SyntheticDistrict],
        config: ScaleConfig,
        n_classes: int,
        threads_per_worker: int | None = 1,
        address: str | None = None,
        num_cpus: int | None = None,
    ) -> None:
        try:
            ray: Any = importlib.import_module("ray")
        except ImportError as exc:
            raise ConfigError("the ray backend needs Ray: pip install 'tclflex[ray]'") from exc
        self._ray = ray
        self._own = not ray.is_initialized()
        if self._own:
            ray.init(
                address=address,
                num_cpus=num_cpus if address is None else None,
                include_dashboard=False,
                log_to_driver=False,
                logging_level="WARNING",
            )
        cpus = float(ray.cluster_resources().get("CPU", 1.0))
        actor = ray.remote(ShardServer)
        per_actor = min(1.0, cpus / len(parts))
        self._actors = [
            actor.options(num_cpus=per_actor, max_restarts=0).remote(p, config, n_classes, threads_per_worker)
            for p in parts
        ]
        self._pids = [int(x) for x in self._get([a.pid.remote() for a in self._actors], "start")]

    @property
    def n_shards(self) -> int:
        return len(self._actors)

    def worker_pids(self) -> list[int]:
        return list(self._pids)

    def _get(self, refs: list[Any], method: str) -> list[Any]:
        ray = self._ray
        out = []
        for k, ref in enumerate(refs):
            try:
                out.append(ray.get(ref))
            except ray.exceptions.RayActorError as exc:
                self.close()
                raise BackendError(
                    f"shard actor {k} died during {method!r}; the run is abandoned and returns no result ({exc})"
                ) from None
            except ray.exceptions.RayError as exc:
                self.close()
                raise BackendError(f"shard actor {k} failed in {method!r}: {exc}") from None
        return out

    def call(self, method: str, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        if len(args) != self.n_shards:
            raise ConfigError(f"{len(args)} argument tuples for {self.n_shards} shards")
        return self._get([a.call.remote(method, *x) for a, x in zip(self._actors, args, strict=True)], method)

    def close(self) -> None:
        for a in self._actors:
            with contextlib.suppress(Exception):  # already gone
                self._ray.kill(a)
        self._actors = []
        if self._own and self._ray.is_initialized():
            self._ray.shutdown()
            self._own = False


def make_backend(
    name: str,
    district: SyntheticDistrict,
    n_shards: int,
    config: ScaleConfig,
    *,
    threads_per_worker: int | None = 1,
    ray_address: str | None = None,
    ray_num_cpus: int | None = None,
) -> Backend:
    """The district's buildings split into ``n_shards`` shards on the named backend."""
    if name not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, got {name!r}")
    parts = [district.subset(i) for i in shard_indices(district.n_buildings, n_shards)]
    n_classes = len(district.base.names)
    if name == "local":
        return LocalBackend(parts, config, n_classes)
    if name == "processes":
        return ProcessBackend(parts, config, n_classes, threads_per_worker)
    return RayBackend(parts, config, n_classes, threads_per_worker, ray_address, ray_num_cpus)
