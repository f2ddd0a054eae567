"""The ``rbx`` command: ``rbx run CONFIG``, ``rbx list`` and ``rbx view PATH``.

User errors (bad config keys, types, ranges, missing files, an ``--out`` that
cannot hold directories, a resume whose config or sweep store no longer
matches the run) exit with status 2 and one message naming the problem; no
traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time
import traceback
from pathlib import Path

from . import _longrun, _view
from ._config import (
    ConfigError,
    RunSettings,
    apply_overrides,
    dumps_toml,
    from_dict,
    read_toml,
    to_dict,
)

_RUNNER_KEYS = {f.name for f in dataclasses.fields(RunSettings)}


ENTRY_POINT_GROUP = "rbx.experiments"


def _experiment_entry_points() -> dict:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def experiment_names() -> list[str]:
    """Names of the experiment kinds registered under the ``rbx.experiments`` entry-point group.

    rbx registers its own kinds (the ``experiments/`` folder, installed as
    ``rbx_experiments``); any installed package can add kinds by declaring
    ``[project.entry-points."rbx.experiments"] my_kind = "my_pkg.my_module"``.
    """
    return sorted(_experiment_entry_points())


def load_experiment(name: str):
    """Import the module registered as experiment kind ``name``: it defines ``Config`` and
    the three steps of :func:`run_experiment` (``compute``, ``figures``, ``summarize``)."""
    eps = _experiment_entry_points()
    if name not in eps:
        raise ConfigError(
            f"experiment = {name!r} is not known; available: {', '.join(sorted(eps))}"
        )
    module = eps[name].load()
    missing = [k for k in EXPERIMENT_FACE if not hasattr(module, k)]
    if missing:
        raise ConfigError(
            f"experiment {name!r} ({eps[name].value}) does not define {', '.join(missing)} "
            f"(an experiment defines {', '.join(EXPERIMENT_FACE)})"
        )
    return module


EXPERIMENT_FACE = ("Config", "compute", "figures", "summarize")


def run_experiment(module, cfg, run) -> dict:
    """The steps of every experiment: ``result = compute(cfg, run.context())``, then
    ``figures(result, run)`` (its figures and arrays into the run directory) and
    ``summarize(result)`` (its metrics, a dict of JSON values)."""
    result = module.compute(cfg, run.context())
    module.figures(result, run)
    return module.summarize(result)


def resolve(config_path: str | Path, overrides: list[str] = ()):
    """Read a config file into (RunSettings, experiment module, experiment Config)."""
    config_path = Path(config_path)
    data = apply_overrides(read_toml(config_path), list(overrides))
    runner = {k: v for k, v in data.items() if k in _RUNNER_KEYS}
    rest = {k: v for k, v in data.items() if k not in _RUNNER_KEYS}
    if "experiment" not in runner:
        raise ConfigError(f"{config_path}: missing required key experiment")
    settings = from_dict(RunSettings, runner)
    if not settings.name:
        settings = dataclasses.replace(settings, name=config_path.stem)
    module = load_experiment(settings.experiment)
    cfg = from_dict(module.Config, rest)
    return settings, module, cfg


def run_config(config_path, overrides=(), out="runs", *, resume=None):
    """Run one config (or continue the unfinished run ``resume``); returns the run directory."""
    import jax

    from ..sim import CheckpointMismatch
    from ._rundir import Run, metrics_to_json, provenance

    if resume is not None:
        resume = _longrun.check_resumable(resume)
        config_path = resume / "config.toml" if config_path is None else config_path
    else:
        out = _longrun.check_output_root(out)
    settings, module, cfg = resolve(config_path, overrides)
    jax.config.update("jax_enable_x64", settings.precision == "float64")
    resolved = {**to_dict(settings), **to_dict(cfg)}
    if resume is not None:  # before anything in the run directory is touched
        _longrun.check_same_config(resume, resolved, dumps_toml, read_toml)
    run = _longrun.open_run(Run, out, settings, resume)
    if resume is None:
        text = dumps_toml(resolved)
        run.save_text("config.toml", text)
        run.save_text(_longrun.ORIGINAL_CONFIG, text)
    prov = provenance(seed=settings.seed, precision=settings.precision)
    run.log(f"output will go to {run.destination}")
    t0 = time.perf_counter()
    try:
        with _longrun.StopOnInterrupt() as run.interrupt:
            metrics = run_experiment(module, cfg, run)
        metrics = {} if metrics is None else dict(metrics)
        metrics = _longrun.float32_caveat(module, settings.precision, metrics, run.log)
        metrics.setdefault("wall_time_s", time.perf_counter() - t0)
        run.save_metrics(metrics)
        prov["wall_time_s"] = time.perf_counter() - t0
        prov["files"] = sorted([*run.files, "provenance.json", "index.html"])
        run.save_json("provenance.json", prov)
        _write_report(run, "done")
    except ConfigError:
        if resume is None:
            shutil.rmtree(run.path, ignore_errors=True)  # a user error: nothing worth keeping
        else:
            _longrun.restore_previous(run.path)
        raise
    except CheckpointMismatch as e:  # the run's sweep store holds another sweep
        before = str(run.path)
        if resume is not None:
            _longrun.restore_previous(run.path)
        failed = run.fail()
        raise ConfigError(
            f"{str(e).replace(before, str(failed))}. The code of the experiment (or rbx) "
            f"computes another sweep than the one this run started; the run is kept "
            f"unchanged in {failed}: start a new run"
        ) from e
    except BaseException as e:
        if resume is not None:
            _longrun.restore_previous(run.path)
        e.run_dir = failed = run.fail()
        _write_report(run, "failed")
        if not isinstance(e, KeyboardInterrupt):
            print(f"rbx: run failed; partial output kept in {failed}", file=sys.stderr)
        raise
    if resume is not None:
        _longrun.drop_previous(run.path)
    final = _longrun.close_run(run)
    if final is None:  # a process other than 0 of a multi-process run
        return None
    print(f"rbx: wrote {final}", file=sys.stderr)
    written = metrics_to_json(metrics)
    summary = {k: v for k, v in written.items() if not isinstance(v, dict | list)}
    if "non_finite" in written:
        summary["non_finite"] = written["non_finite"]
    print(json.dumps(summary, indent=2))
    return final


def _write_report(run, status: str) -> None:
    """The run's ``index.html``, from what it wrote. The page is derived from the run's
    files: one that cannot be written is said on stderr and never fails the run (nor
    replaces a failed run's own error)."""
    try:
        run.save_report(status=status)
    except Exception as e:  # noqa: BLE001  (any error of the page: the run itself stands)
        print(f"rbx: could not write the run's report index.html: {e}", file=sys.stderr)


def _config_dirs() -> list[Path]:
    import rbx_experiments

    shipped = Path(rbx_experiments.__file__).resolve().parent.parent / "configs"
    dirs = [Path.cwd() / "configs", shipped]
    out = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def list_all(stream=None):
    """Print the experiments and the shipped configs (to ``stream``, default stdout)."""
    stream = sys.stdout if stream is None else stream
    print("experiments:", file=stream)
    for name in experiment_names():
        module = load_experiment(name)
        doc = (module.__doc__ or "").strip().splitlines()
        print(f"  {name:20s} {doc[0] if doc else ''}", file=stream)
    for d in _config_dirs():
        print(f"configs ({d}):", file=stream)
        for p in sorted(d.glob("*.toml")):
            try:
                exp = read_toml(p).get("experiment", "?")
            except ConfigError:
                exp = "(invalid TOML)"
            print(f"  {p.name:36s} experiment = {exp}", file=stream)


def _use_all_cpu_cores():
    """Expose one XLA CPU device per core so sweeps shard over all of them.

    Runs before JAX's backend starts (the first computation), only in the
    command-line entry point, and only if the user has not chosen a device
    count in ``XLA_FLAGS``; ``RBX_CPU_DEVICES=1`` keeps a single CPU device.
    GPUs are unaffected (the flag counts host devices only).
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    raw = os.environ.get("RBX_CPU_DEVICES", "")
    try:
        n = int(raw) if raw else len(os.sched_getaffinity(0))
    except (ValueError, AttributeError):
        n = os.cpu_count() or 1
    if n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def main(argv=None, *, default_compile_cache: bool = False) -> int:
    """Parse ``argv`` and run a command; returns the exit status.

    ``default_compile_cache``: switch JAX's persistent compilation cache on
    unless ``--no-compile-cache`` (the console script does; in-process callers
    such as tests get it only with ``--compile-cache DIR``).
    """
    parser = argparse.ArgumentParser(prog="rbx", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="run an experiment from a TOML config")
    p_run.add_argument(
        "config", nargs="?", help="path to a TOML config (see `rbx list`); optional with --resume"
    )
    p_run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (dotted for tables, TOML value syntax); repeatable",
    )
    p_run.add_argument(
        "--out", default="runs", help="root directory for run outputs (default: runs)"
    )
    _longrun.add_arguments(p_run)
    sub.add_parser("list", help="list experiments and shipped configs")
    _view.add_arguments(sub.add_parser("view", help=_view.HELP, description=_view.HELP))
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            list_all()
        elif args.command == "view":
            return _view.view(args)
        else:
            _longrun.setup(args, parser, default_compile_cache=default_compile_cache)
            run_config(args.config, args.overrides, args.out, resume=args.resume)
    except ConfigError as e:
        print(f"rbx: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `rbx list | head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt as e:
        print(_longrun.interrupted_message(e, getattr(e, "run_dir", None)), file=sys.stderr)
        return 130
    except OSError as e:
        if not _longrun.is_disk_full(e):
            traceback.print_exc()
        else:
            print(f"rbx: error: {e}", file=sys.stderr)
        return 1
    except Exception:
        traceback.print_exc()
        return 1
    return 0


def console_main():
    """The ``rbx`` console script: use every CPU core, then :func:`main`."""
    _use_all_cpu_cores()
    sys.exit(main(default_compile_cache=True))


if __name__ == "__main__":
    console_main()
