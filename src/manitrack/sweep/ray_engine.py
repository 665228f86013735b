"""The Ray engine: the same chunks, each one task (one CPU) on a cluster (``--address``) or a
local instance of ``--workers`` CPUs; a task whose worker dies is run again (``max_retries``).
On a cluster, this package is shipped to the workers and ``--keep-logs`` needs the output
folder on a shared file system (docs/sweeps.md).
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from manitrack.errors import ConfigurationError

MAX_RETRIES = 3  # times a chunk is run again after its worker died
INSTALL = ('--engine ray needs Ray: pip install "manitrack[ray]" (or pip install "ray>=2.40"), '
           "or use --engine local")


def require_ray():
    try:
        import ray
    except ImportError as exc:
        raise ConfigurationError(INSTALL) from exc
    return ray


def shipped_package(tmp: Path) -> Path:
    """This package as a cluster's workers get it (``py_modules``): with the robot registry
    inside. A source checkout keeps ``robots/`` beside ``src/``, outside the package, where a
    worker would not find it and would load example-robot-data's robot of the same name."""
    import manitrack
    from manitrack.model.registry import registry_dirs

    pkg = Path(manitrack.__file__).parent
    if (pkg / "robots").is_dir():  # an installed wheel holds its registry
        return pkg
    dest = tmp / "manitrack"
    shutil.copytree(pkg, dest, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(registry_dirs()[-1], dest / "robots")
    return dest


def _chunk_task(sweep, indices, logs_dir):
    from manitrack.sweep.engine import one_thread, run_chunk

    one_thread()
    return run_chunk(sweep, indices, threads=1, logs_dir=logs_dir)


def run_chunks_on_ray(sweep, plan: list[list[int]], todo: list[int],
                      finished: Callable[[int, list[dict]], None], *, workers: int,
                      address: str | None = None, logs_dir: str | None = None) -> None:
    """Run chunks ``todo`` of ``plan`` as Ray tasks, each sent its chunk's runs in a ``Sweep`` of
    its own; call ``finished(k, rows)`` as each ends."""
    ray = require_ray()
    from manitrack.sweep.engine import Sweep, collect

    env = {"env_vars": {"OMP_WAIT_POLICY": "passive"}}
    started = False
    if not ray.is_initialized():
        if address:
            with tempfile.TemporaryDirectory() as tmp:  # uploaded by ray.init
                env["py_modules"] = [str(shipped_package(Path(tmp)))]
                ray.init(address=address, runtime_env=env, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, runtime_env=env,
                     log_to_driver=False, configure_logging=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(_chunk_task)
        collect({task.remote(Sweep(sweep.name, {i: sweep.runs[i] for i in plan[k]}), plan[k],
                             logs_dir).future(): k for k in todo}, finished)
    finally:
        if started:
            ray.shutdown()
