"""The execution engine for studies and tuning trials: ``fn(item, **kwargs)`` over many items on
dask.distributed workers (a LocalCluster on 127.0.0.1, or any scheduler), results in item order.

A built controller travels to the workers as a :class:`ControllerPackage` (its files' bytes), so
workers need no shared filesystem; each worker process materialises it once in a cache directory
keyed by its content hash.  ``fn`` must be a module-level function, and remote workers need the
same version of nhmpc-codegen installed (``pip install nhmpc-codegen``) to import it.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..run.controller import Controller, NotBuiltError, read_metadata


class TaskError(RuntimeError):
    """A task raised on a worker; ``index`` is the position of its item in ``items``."""

    def __init__(self, index: int, item, exc: BaseException):
        self.index, self.item = index, item
        super().__init__(f"task {index} (item {item!r}) failed: {type(exc).__name__}: {exc}")


_MATERIALISED: dict = {}   # digest -> Path, per process


def _cache_root() -> Path:
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"nhmpc-cache-{uid}"


@dataclass(frozen=True)
class ControllerPackage:
    """A built controller as bytes: lib<name>.so, controller.json and design.json (if present)."""
    name: str
    files: tuple        # ((filename, bytes), ...)
    digest: str         # sha256 over the names and contents

    @staticmethod
    def _hash(files) -> str:
        h = hashlib.sha256()
        for fname, data in files:
            h.update(fname.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
        return h.hexdigest()

    @classmethod
    def from_outdir(cls, outdir) -> "ControllerPackage":
        outdir = Path(outdir)
        if not (outdir / "controller.json").is_file():
            raise NotBuiltError(f"{outdir}: no controller.json (run the generator first)")
        name = read_metadata(outdir)["name"]
        lib = outdir / f"lib{name}.so"
        if not lib.is_file():
            raise NotBuiltError(f"{outdir}: controller not built: run make -C {outdir}")
        names = [lib.name, "controller.json"] + (["design.json"] if (outdir / "design.json").is_file() else [])
        files = tuple((n, (outdir / n).read_bytes()) for n in names)
        return cls(name=name, files=files, digest=cls._hash(files))

    def outdir(self) -> Path:
        """The package as a directory, written once per process (atomically, by rename) under
        ``tempfile.gettempdir()/nhmpc-cache-<uid>/<digest>/`` and reused across processes."""
        done = _MATERIALISED.get(self.digest)
        if done is not None:
            return done
        root = _cache_root()
        target = root / self.digest
        if not all((target / n).is_file() for n, _ in self.files):
            root.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{self.digest[:16]}-", dir=root))
            try:
                for fname, data in self.files:
                    (tmp / fname).write_bytes(data)
                if self._hash(tuple((n, (tmp / n).read_bytes()) for n, _ in self.files)) != self.digest:
                    raise OSError(f"{tmp}: written files do not match digest {self.digest}")
                try:
                    os.rename(tmp, target)
                except OSError:          # another process got there first: use its copy
                    if not all((target / n).is_file() for n, _ in self.files):
                        raise
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        _MATERIALISED[self.digest] = target
        return target

    def controller(self, **options) -> Controller:
        return Controller(self.outdir(), **options)


class Engine:
    """``with Engine() as e: results = e.map(fn, items, package=pkg)``.

    scheduler None: a LocalCluster of ``n_workers`` (default os.cpu_count()) single-threaded
    worker processes on 127.0.0.1 without a dashboard; else the address of a running scheduler
    (``tcp://host:8786``)."""

    def __init__(self, scheduler: str | None = None, n_workers: int | None = None,
                 progress: bool = True):
        from distributed import Client, LocalCluster

        self.progress = progress
        self._cluster = None
        if scheduler is None:
            n = int(n_workers or os.cpu_count() or 1)
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         host="127.0.0.1", dashboard_address=None,
                                         # no dashboard; the scheduler's remaining HTTP routes
                                         # (health, metrics) on a free loopback port, not 8787
                                         scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                         silence_logs=logging.CRITICAL)
            self.client = Client(self._cluster)
            self.description = f"LocalCluster with {n} worker{'s' if n != 1 else ''}"
        else:
            self.client = Client(scheduler, timeout="30s")
            n = len(self.client.scheduler_info().get("workers", {}))
            self.description = f"scheduler {scheduler} ({n} worker{'s' if n != 1 else ''} at start)"

    def map(self, fn, items, **kwargs) -> list:
        """``[fn(item, **kwargs) for item in items]`` on the workers, in the order of ``items``.

        kwargs are scattered once to every worker (not sent per task).  Tasks are pure: a task
        lost with its worker is recomputed by Dask.  Raises TaskError if a task raises."""
        from distributed import as_completed

        items = list(items)
        if not items:
            return []
        # each value as one piece ([v]: scatter would split a dict or list and key a dict's
        # entries by its own keys), under a fresh key (hash=False), so the task keys are new
        # too: reusing a key that this map cancels below races with its release in Dask
        shared = {k: self.client.scatter([v], broadcast=True, hash=False)[0]
                  for k, v in kwargs.items()}
        where: dict = {}                     # key -> indices (identical items share a pure key)
        unique = {}
        for i, f in enumerate(self.client.map(fn, items, **shared)):
            where.setdefault(f.key, []).append(i)
            unique.setdefault(f.key, f)
        results: dict = {}
        bar = None
        if self.progress and sys.stderr.isatty():
            from tqdm import tqdm
            bar = tqdm(total=len(items), desc=getattr(fn, "__name__", "tasks"), unit="task",
                       leave=False)
        try:
            for fut in as_completed(list(unique.values())):
                first = where[fut.key][0]
                if fut.status == "error":
                    exc = fut.exception()
                    raise TaskError(first, items[first], exc) from exc
                value = fut.result()
                del unique[fut.key]          # released: a lost worker need not recompute it
                for j in where[fut.key]:
                    results[j] = value
                if bar is not None:
                    bar.update(len(where[fut.key]))
        finally:
            if bar is not None:
                bar.close()
            self.client.cancel(list(unique.values()))
            self.client.cancel(list(shared.values()))
        return [results[i] for i in range(len(items))]

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def start_engine(scheduler, workers):
    """The engine of nhmpc-study's --scheduler/--workers, or None after a one-line error on
    stderr (the caller exits 2)."""
    import sys
    try:
        return Engine(scheduler, workers, progress=True)
    except (OSError, TimeoutError) as exc:
        print(f"error: --scheduler: cannot connect to {scheduler}: {exc}", file=sys.stderr)
        return None
