"""Every job of a command composed and checked before Hydra writes anything.

    argv --> compose (as Hydra will) --> the job list (a sweep expanded as Hydra's basic sweeper does:
    the preset's hydra.sweeper.params, then the command line's overrides) --> for each job: schema
    keys, numbers, device, the selected strategy's and agent's `check_config`

A problem is raised as one ConfigError naming it, the valid choices and a near match where there is
one, so a command that cannot run exits 2 without a run or sweep directory. Hydra's own composition
errors (an unknown option, a key that does not exist, a value of the wrong type) are re-said in the
same one-line form.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

from hydra import initialize_config_module
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict

from klperbench import capabilities, families, private_apis, registry
from klperbench.checks import check_numbers, check_precision, check_precision_names, check_schema
from klperbench.cli.composition_errors import hydra_message, launcher_key_message
from klperbench.cli.overrides import FLAG_VALUE, NOT_A_RUN
from klperbench.config import JOB_DIGITS, klper_default
from klperbench.envs import naming
from klperbench.errors import CheckpointError, ConfigError, KlperbenchError
from klperbench.hardware import available_memory, memory_and_swap, resolve_device
from klperbench.launch.executor import executor
from klperbench.launch.grouping import groups, processes_at_once, replay_bytes
from klperbench.run.rundir import finished_status, read_status


def _overrides(argv: list[str]) -> tuple[list[str], bool] | None:
    """(the overrides, whether -m was given), or None when the command composes no job."""
    overrides, multirun, skip = [], False, False
    for arg in argv:
        if skip:
            skip = False
            continue
        if arg in NOT_A_RUN:
            return None
        if arg in ("-m", "--multirun"):
            multirun = True
        elif arg in FLAG_VALUE:  # --cfg job, --package PKG
            skip = True
        elif arg.startswith("-"):
            continue  # --resolve and other flags that take no value
        else:
            overrides.append(arg)
    return overrides, multirun


planned: tuple[list, DictConfig] | None = None  # a sweep's jobs (config, run dir) and launcher, for its work line (main.py)
composed_mode: tuple | None = None  # (the command's hydra.mode,) as composed here, for Hydra's main (main.py); None: not composed


def check_command(argv: list[str]) -> int:
    """Compose and check every job `argv` would run; returns the number of jobs. Raises ConfigError.
    A sweep that would leave cores idle (`launcher_advice`) gets a note on stderr, and runs.
    Registers the strategies and agents first (idempotent): without them every `buffer=` and `agent=`
    choice would be reported unknown, with no valid choices."""
    global planned, composed_mode
    planned = composed_mode = None
    parsed = _overrides(argv)
    if parsed is None:
        return 0
    overrides, multirun = parsed
    registry.register_configs()
    private_apis.clear_hydra()
    with initialize_config_module(config_module="klperbench.conf", version_base="1.3"):
        hydra = private_apis.hydra_session()
        master, multirun = _master(hydra, overrides, multirun)
        composed_mode = (master.hydra.mode,)
        trains = not any(a in ("--cfg", "-c") for a in argv)  # --cfg job prints a config: nothing trains
        if not multirun:
            check_job(master)
            check_task_name(hydra, master)
            _say(thread_advice([master]))
            return 1
        check_launcher_keys(hydra, overrides, master.hydra.launcher)
        check_launcher(master.hydra.launcher)
        check_repeated_values(hydra, master)
        jobs = sweep_jobs(hydra, master)
        os.environ[JOB_DIGITS] = str(job_digits(master, len(jobs)))  # kb_job_num: the subdirs' numbers, zero-padded
        checked: dict[tuple[str, ...], DictConfig] = {}  # jobs that differ only in the seed compose alike: check one
        configs = []
        for number, job in enumerate(jobs):
            try:
                configs.append(_check_sweep_job(hydra, master, job, checked))
            except ConfigError as e:
                raise ConfigError(f"sweep job {number} ({' '.join(_varying(job, jobs))}): {e}") from None
        check_job_dirs(master, jobs, configs)
        plain = _plain_configs(configs)
        check_ensemble_memory(master.hydra.launcher, plain)
        _say(thread_advice(configs) or launcher_advice(master.hydra.launcher, configs, finished_runs(master)))
        _say(earlier_sweep_advice(master))
        if trains:
            dirs = [Path(str(c.hydra.sweep.dir)) / str(c.hydra.sweep.subdir) for _, c in _job_configs(jobs, configs)]
            planned = (list(zip(plain, dirs)), master.hydra.launcher)
        return len(jobs)


def _plain_configs(configs: list[DictConfig]) -> list[DictConfig]:
    """Each job's config without `hydra` (`_without_hydra`), made once per config object: the jobs of a
    sweep that differ only in the seed share one (`_check_sweep_job`), and what reads these (the memory
    check, the work line) does not read the seed."""
    made: dict[int, DictConfig] = {}
    for c in configs:
        if id(c) not in made:
            made[id(c)] = _without_hydra(c)
    return [made[id(c)] for c in configs]


def job_digits(master: DictConfig, n_jobs: int) -> int:
    """The width of a sweep's job numbers in its directories: enough for its largest, or where its
    directory already holds jobs (resume=, a sweep run again into it), the width they were named with."""
    width = len(str(max(n_jobs - 1, 0)))
    where = OmegaConf.select(master, "hydra.sweep.dir", throw_on_resolution_failure=False)
    if where is None or not Path(str(where)).is_dir():
        return width
    heads = [d.name.split("_", 1)[0] for d in Path(str(where)).iterdir() if (d / ".hydra").is_dir()]
    heads = [h for h in heads if h.isdigit()]
    padded = [h for h in heads if len(h) > 1 and h.startswith("0")]
    if padded:
        return len(padded[0])
    return 1 if any(len(h) < width for h in heads) else width


def _say(note: str | None) -> None:
    if note is not None:
        print(f"klperbench: note: {note}", file=sys.stderr, flush=True)


def thread_advice(configs: list[DictConfig]) -> str | None:
    """What to say when a job asks for more torch threads than this machine has cores: the threads
    take turns on the cores and each waits for the slowest (docs/ensembles.md, "Parallel multirun": 2 threads on a
    shared 2-core machine lost several-fold)."""
    cores = os.cpu_count() or 1
    asked = max((int(t) for t in (c.get("threads") for c in configs) if t is not None), default=0)
    if asked <= cores or all(resolve_device(str(c.device)).type != "cpu" for c in configs):
        return None
    return (
        f"threads={asked} is more than this machine's {cores} cores: torch's threads would share cores and wait "
        f"for each other; threads={cores} (or threads=null: one per core) uses every core once"
    )


def check_launcher_keys(hydra, overrides: list[str], launcher: DictConfig) -> None:
    """A key added to hydra.launcher that its launcher does not declare (+hydra.launcher.max_members=8
    under the basic launcher: Hydra's own error comes later, as a TypeError) is refused, naming the
    launcher that has it."""
    schema = OmegaConf.get_type(launcher)
    if not dataclasses.is_dataclass(schema):
        return
    declared = [f.name for f in dataclasses.fields(schema) if f.name != "_target_"]
    for key in launcher.keys():
        if str(key) not in (*declared, "_target_"):
            raise ConfigError(launcher_key_message(str(key), hydra, overrides, declared))


def check_launcher(launcher: DictConfig) -> None:
    """The ensemble launcher's options (hydra/launcher=ensemble, ensemble.py), and a SLURM launcher on a
    machine without SLURM (submitit's own check would come after Hydra wrote the sweep's directory)."""
    target = str(launcher.get("_target_", ""))
    if target.endswith(".SlurmLauncher") and shutil.which("srun") is None:
        raise ConfigError(
            "a SLURM launcher (hydra/launcher=slurm or submitit_slurm) submits the jobs to SLURM, and this machine has no srun: "
            "submit from a node of the "
            "cluster (its login node), or leave hydra/launcher out to train the sweep here"
        )
    if not target.endswith(".EnsembleLauncher"):
        return
    for key in ("max_members", "groups_at_once"):
        value = launcher.get(key)
        if value is not None and (not isinstance(value, int) or value < 1):
            raise ConfigError(
                f"hydra.launcher.{key} must be an integer >= 1 or null (automatic), got {value!r} "
                "(max_members: runs trained together in one process; groups_at_once: such processes at a time)"
            )
    if launcher.get("cluster") == "ray":
        try:
            executor(launcher, Path("."), 1)  # Ray installed; its init arguments are Ray's to check
        except ValueError as e:
            raise ConfigError(str(e)) from None
    elif launcher.get("cluster") is not None:
        for key, least in (("timeout_min", 1), ("array_parallelism", 1), ("signal_delay_s", 0), ("max_num_timeout", 0)):
            if not isinstance(launcher.get(key), int) or launcher.get(key) < least:
                raise ConfigError(f"hydra.launcher.{key} must be an integer >= {least}, got {launcher.get(key)!r}")
        with tempfile.TemporaryDirectory() as folder:
            try:
                executor(launcher, Path(folder), 1)
            except ValueError as e:
                raise ConfigError(str(e)) from None


def check_ensemble_memory(launcher: DictConfig, configs: list[DictConfig]) -> None:
    """The ensemble launcher's groups (here, not on a cluster) must fit in memory once their replay
    storage is full: at most groups_at_once groups at a time, the largest counted. Refused with the
    max_members that fits, rather than the OOM killer hours into the sweep. `configs`: the jobs' configs
    without `hydra` (`_plain_configs`)."""
    if not str(launcher.get("_target_", "")).endswith(".EnsembleLauncher") or launcher.get("cluster") is not None or not configs:
        return
    available = available_memory()
    if available is None:
        return
    at_once = processes_at_once(launcher.get("groups_at_once"), configs[0])
    planned = groups([(c, None) for c in configs], launcher.get("max_members"), at_once)
    need = []
    for group in planned:
        cfg = group[0][0]
        dims = _env_dims(cfg.env)
        if dims is None:
            return  # an env that cannot be made is that job's own failure, said when it runs
        need.append((len(group), replay_bytes(cfg, *dims), cfg.env.name))
    peak = sorted(need, key=lambda n: n[0] * n[1], reverse=True)[:at_once]
    total = sum(k * per + PROCESS_BYTES for k, per, _ in peak)
    if total <= 0.9 * available:
        return
    per_member = max(per for _, per, _ in peak)
    fits = lambda groups_at_once: int((0.9 * available / groups_at_once - PROCESS_BYTES) // per_member)  # noqa: E731
    if fits(len(peak)) >= 1:
        hint = f"set hydra.launcher.max_members={fits(len(peak))}"
    elif fits(1) >= 1:
        hint = f"set hydra.launcher.groups_at_once=1 hydra.launcher.max_members={fits(1)}"
    else:
        hint = f"one run alone needs {per_member / 1e9:.1f} GB: set a smaller buffer.capacity"
    k, per, env = peak[0]
    raise ConfigError(
        f"the ensemble's groups would need about {total / 1e9:.1f} GB once their replay memory is full "
        f"({len(peak)} group(s) at a time, the largest {k} runs x {per / 1e9:.2f} GB on {env}), "
        f"more than 90% of the {available / 1e9:.1f} GB available; {hint}"
    )


def launcher_advice(launcher: DictConfig, configs: list[DictConfig], finished: int = 0) -> str | None:
    """What to say when a CPU sweep under Hydra's basic launcher (the default) would leave cores idle:
    it trains its jobs one after another, each with `threads` torch threads (1 by default), so on a
    2-core machine the mission sweep's 15 jobs would take one core for the whole sweep. None where
    nothing idles: one job left to train (`finished` of them are done and will be skipped: a resumed
    sweep), one core, or jobs that take every core (threads=null, or >= the cores)."""
    cores = os.cpu_count() or 1
    left = len(configs) - finished
    if str(launcher.get("_target_", "")) != private_apis.BASIC_LAUNCHER or left < 2 or cores < 2:
        return None
    threads = [c.get("threads") for c in configs]
    if any(t is None or int(t) >= cores for t in threads) or any(resolve_device(str(c.device)).type != "cpu" for c in configs):
        return None
    used = max(int(t) for t in threads)
    done = f" (the other {finished} have finished)" if finished else ""
    return (
        f"the basic launcher trains these {left} jobs{done} one after another with {used} torch thread(s) "
        f"each, so the sweep uses {used} of this machine's {cores} cores. hydra/launcher=ensemble trains them in batched "
        f"groups on every core (its speed against one job per core: benchmarks/README.md); "
        f"hydra/launcher=joblib hydra.launcher.n_jobs={cores // used} runs {cores // used} jobs at once"
    )


def finished_runs(master: DictConfig) -> int:
    """How many runs in the sweep's directory have finished (`resume=` a sweep, or a sweep run again
    into its directory): their jobs are reported and skipped, not trained again."""
    where = OmegaConf.select(master, "hydra.sweep.dir", throw_on_resolution_failure=False)
    if where is None or not Path(str(where)).is_dir():
        return 0
    return sum((read_status(s.parent) or {}).get("status") == "finished" for s in Path(str(where)).glob("*/status.json"))


def _without_hydra(cfg: DictConfig) -> DictConfig:
    """A job's config as its task function sees it (what ensemble.group_key groups by)."""
    plain = OmegaConf.to_container(cfg, resolve=False)
    plain.pop("hydra", None)
    return OmegaConf.create(plain)


PROCESS_BYTES = 500 * 2**20  # a group's process: torch, the simulator, networks and Adam state, rounded up


def _env_dims(env_cfg: DictConfig) -> tuple[int, int, int] | None:
    """(obs, action, goal) sizes of a task (goal 0 without goals), made once here; None if it cannot
    be made (said when it runs).
    The simulator's own warnings stay quiet: the runs log them."""
    quiet = logging.getLogger("klperbench.mujoco")
    was, quiet.disabled = quiet.disabled, True
    try:
        from klperbench.envs.goals import goal_spec
        from klperbench.families import make_env

        env = make_env(env_cfg, seed=0)
        goals = goal_spec(env)
        dims = int(env.observation_space.shape[0]), int(env.action_space.shape[0]), goals.goal_dim if goals else 0
        env.close()
        return dims
    except Exception:
        return None
    finally:
        quiet.disabled = was


def _check_sweep_job(hydra, master: DictConfig, job: list[str], checked: dict) -> DictConfig:
    seeds = [o.partition("=")[2] for o in job if o.lstrip("+~").startswith("seed=")]
    if seeds and seeds[-1].lstrip("-").isdigit() and int(seeds[-1]) < 0:
        raise ConfigError(f"seed must be >= 0, got {seeds[-1]}")
    key = tuple(o for o in job if not o.lstrip("+~").startswith("seed="))
    if key in checked:
        return checked[key]
    try:
        cfg = hydra.load_sweep_config(master, job)
    except Exception as e:
        raise ConfigError(hydra_message(e, hydra, job)) from None
    check_job(cfg)
    check_task_name(hydra, cfg)
    checked[key] = cfg
    return cfg


def _master(hydra, overrides: list[str], multirun: bool) -> tuple[DictConfig, bool]:
    """The command's config composed as Hydra will compose it, and whether it is a multirun: -m, or
    else hydra.mode=MULTIRUN in the config (a preset's). Hydra learns the mode from a first composition
    that ignores sweeps; here that one is made only where the run-mode composition does not settle it
    (it failed, as a sweep without -m does, or its config asks for a multirun)."""
    if multirun:
        try:
            return _compose(hydra, overrides, RunMode.MULTIRUN), True
        except ConfigError as e:
            raise ConfigError(f"{e}{_swept_group_hint(str(e), overrides)}") from None
    try:
        run = _compose(hydra, overrides, RunMode.RUN)
        if str(run.hydra.mode) != "RunMode.MULTIRUN":
            return run, False
    except ConfigError:
        if str(_compose(hydra, overrides, RunMode.MULTIRUN, validate_sweeps=False).hydra.mode) != "RunMode.MULTIRUN":
            raise
    return _compose(hydra, overrides, RunMode.MULTIRUN), True


def _swept_group_hint(message: str, overrides: list[str]) -> str:
    """Under -m Hydra applies a key outside the sweep to the default choice of its group before the sweep
    picks each job's (`-m buffer=per,uniform buffer.alpha=0.5` sets the default klper's alpha): where
    the unknown key is of a swept group, say so and give the '++' form, which sets it in each job's
    choice (and is refused, per job, where that choice has no such key)."""
    swept = {o.partition("=")[0] for o in overrides if "=" in o and "," in o.partition("=")[2] and "." not in o.partition("=")[0]}
    for group in swept:
        bad = next((o for o in overrides if o.startswith(f"{group}.") and message.startswith(f"unknown key {o.partition('=')[0]}:")), None)
        if bad:
            return (
                f"; under -m, {bad.partition('=')[0]} outside the sweep is set in the default {group} before the sweep picks each "
                f"job's {group}: write ++{bad} to set it in each job's {group}"
            )
    return ""


def _compose(hydra, overrides: list[str], mode, validate_sweeps: bool = True) -> DictConfig:
    try:
        return hydra.compose_config("config", overrides, run_mode=mode, from_shell=True, validate_sweep_overrides=validate_sweeps)
    except Exception as e:
        raise ConfigError(hydra_message(e, hydra, overrides)) from None


def _sweep_arguments(hydra, master: DictConfig) -> list:
    params = master.hydra.sweeper.get("params") or {}
    arguments = [f"{k}={v}" for k, v in params.items()] + [str(o) for o in master.hydra.overrides.task]
    return hydra.parse_overrides(arguments)


def sweep_jobs(hydra, master: DictConfig) -> list[list[str]]:
    """The overrides of each job, in Hydra's basic sweeper's order (its own expansion code)."""
    return private_apis.sweep_jobs(_sweep_arguments(hydra, master))


def check_repeated_values(hydra, master: DictConfig) -> None:
    """A value swept twice (`seed=0,0`, `seed=0-4,3`, `buffer=klper,per,klper`) makes two jobs of one run:
    the repeat trains the same numbers again and a report counts it once (report/collect.py)."""
    for o in _sweep_arguments(hydra, master):
        values = [str(v) for v in o.sweep_string_iterator()] if o.is_sweep_override() else []
        repeated = sorted({v for v in values if values.count(v) > 1}, key=values.index)
        if repeated:
            raise ConfigError(
                f"{o.input_line or o.get_key_element()} sweeps {', '.join(repeated)} more than once: each repeat "
                "is a second job of the same run, trained again and counted once in a report; drop the repeat"
            )


def _job_configs(jobs: list[list[str]], configs: list[DictConfig]):
    """(number, the job's full config with its seed and hydra.job.num, as its launcher sets them). The
    configs of jobs that differ only in the seed are one object (`_check_sweep_job`): it is copied once
    here, and that copy set to each job in turn, so a yielded config holds only until the next is yielded."""
    copies: dict[int, DictConfig] = {}
    for number, (job, shared) in enumerate(zip(jobs, configs)):
        seeds = [o.partition("=")[2] for o in job if o.lstrip("+~").startswith("seed=")]
        if id(shared) not in copies:
            copies[id(shared)] = shared.copy()
        cfg = copies[id(shared)]
        with open_dict(cfg):
            cfg.hydra.job.num = number
            cfg.seed = int(seeds[-1]) if seeds else shared.seed
        yield number, cfg


def check_job_dirs(master: DictConfig, jobs: list[list[str]], configs: list[DictConfig]) -> None:
    """Each job needs a directory of its own, and one that holds no finished run of another config. A
    `hydra.sweep.subdir` that names none of what tells jobs apart (`hydra.sweep.subdir=same`), or a sweep
    run again into its directory with another budget, made a job refused in its child while the
    directory's earlier run still said 'finished': the sweep ended 'all finished', exit 0, with the old
    run's numbers. Checked per job only where the template lacks the job number or the directory exists."""
    template = str(OmegaConf.to_container(master.hydra.sweep, resolve=False).get("subdir"))
    distinct = len(jobs) < 2 or "hydra.job.num" in template or "hydra.job.id" in template
    where = OmegaConf.select(master, "hydra.sweep.dir", throw_on_resolution_failure=False)
    if distinct and (where is None or not Path(str(where)).is_dir()):
        return
    first: dict[str, int] = {}
    for number, cfg in _job_configs(jobs, configs):
        subdir = str(cfg.hydra.sweep.subdir)
        if subdir in first:
            raise ConfigError(
                f"hydra.sweep.subdir={template} puts sweep jobs {first[subdir]} and {number} into one directory "
                f"({subdir}); each job needs its own: put ${{hydra.job.num}} in it, as the default does "
                "(${hydra.job.num}_${agent.name}_${buffer.name}_...)"
            )
        first[subdir] = number
        run_dir = Path(str(cfg.hydra.sweep.dir)) / subdir
        if (read_status(run_dir) or {}).get("status") == "finished":
            try:
                finished_status(run_dir, OmegaConf.to_yaml(_without_hydra(cfg), resolve=True))
            except CheckpointError as e:
                raise ConfigError(f"sweep job {number} ({' '.join(_varying(jobs[number], jobs))}): {e}") from None


def earlier_sweep_advice(master: DictConfig) -> str | None:
    """What to say when the sweep directory holds an earlier sweep of other overrides: Hydra's
    multirun.yaml will record this command alone, so resume= of the directory replays this sweep's
    jobs only (the earlier jobs' directories stay, and a report reads them)."""
    where = OmegaConf.select(master, "hydra.sweep.dir", throw_on_resolution_failure=False)
    saved = Path(str(where)) / "multirun.yaml" if where is not None else None
    if saved is None or not saved.is_file():
        return None
    try:
        earlier = [str(o) for o in OmegaConf.load(saved).hydra.overrides.task]
    except Exception:  # damaged: this sweep's multirun.yaml replaces it, and resume= reads the new one
        return None
    now = [str(o) for o in master.hydra.overrides.task]
    if sorted(earlier) == sorted(now):
        return None
    return (
        f"{where} holds an earlier sweep ({' '.join(earlier) or 'no overrides'}); its multirun.yaml will record "
        f"this command only, so resume={where} will replay this sweep's jobs, not the earlier ones "
        "(their directories stay, and klperbench-report reads them); a new hydra.sweep.dir keeps the two apart"
    )


def _varying(job: list[str], jobs: list[list[str]]) -> list[str]:
    """The overrides of `job` that differ between jobs (what tells it apart), else all of them."""
    varying = [o for i, o in enumerate(job) if any(len(j) != len(job) or j[i] != o for j in jobs)]
    return varying or job


def check_task_name(hydra, cfg: DictConfig) -> None:
    """A named env preset made to train another task keeps its name, so its runs would be filed and
    reported as the preset's task (`env=hopper env.id=Walker2d-v5`): refused (envs/naming.py)."""

    choice = str(cfg.hydra.runtime.choices.get("env"))
    chosen = hydra.preset("env", choice)
    if chosen is None or naming.names_itself(chosen):
        return
    env = OmegaConf.to_container(cfg.env, resolve=True)
    identity = families.family_of(env).identity
    if not naming.changed_task(env, chosen, identity) or not families.task_exists(env):
        return  # the same task; or none at all, which making it names with near matches (env.id=Hoper-v5)
    presets = {name: hydra.preset("env", name) for name in hydra.group_options("env")}
    error = naming.renamed_task(env, choice, presets, identity)
    if error:
        raise ConfigError(error)


def check_job(cfg: DictConfig) -> None:
    """Everything about one job's config that can be known without building it."""
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.pop("hydra", None)
    entries = registry.discover()
    check_plugins(cfg, entries)
    agent = entries["agents"].get(str(cfg.agent.name))
    strategy = entries["strategies"].get(str(cfg.buffer.name))
    usable = lambda e: e is not None and e.error is None and e.cls is not None  # noqa: E731
    family = families.family_of(cfg.env)
    check_schema(
        cfg,
        agent.cls.Config if usable(agent) else None,
        strategy.cls.Config if usable(strategy) else None,
        registry.option_configs(),
        family.Config,
    )
    check_numbers(cfg)
    family.check_config(cfg.env)
    check_storage_fits(cfg)
    check_precision_names(str(cfg.precision), cfg.get("scoring_precision"))
    if usable(agent):  # what the agent cannot do at all comes before what this machine cannot do
        agent.cls.check_config(OmegaConf.to_object(cfg.agent))  # typed, as the run will hand it over
        check_agent_supports(agent, cfg)
    check_precision(str(cfg.precision), resolve_device(str(cfg.device)), cfg.get("scoring_precision"))
    if usable(strategy) and (usable(agent) or not klper_default_keys(cfg)):  # a broken agent fails its own job
        check_klper_defaults(cfg)
        strategy.cls.check_config(OmegaConf.to_object(cfg.buffer))
    check_relabelling(cfg, agent.cls if usable(agent) else None, entries["relabellers"].get(str(cfg.relabel.name)))


SMALLEST_ROW = 4 * (2 + 1 + 2 + 3)  # bytes of a storage row at one obs and one action dimension (grouping.replay_bytes)


def check_storage_fits(cfg: DictConfig) -> None:
    """A buffer.capacity whose storage could not be allocated on this machine at all (the storage is
    allocated whole when the run is built, though only the rows it fills take memory): refused, naming
    the size, rather than an allocator's error when the run (or its ensemble member) is built."""
    capacity, machine = int(cfg.buffer.capacity), memory_and_swap()
    if machine is not None and capacity * SMALLEST_ROW > machine:
        fits = machine // SMALLEST_ROW
        raise ConfigError(
            f"buffer.capacity={capacity} needs at least {capacity * SMALLEST_ROW / 1e9:.0f} GB for its storage, more than this "
            f"machine's {machine / 1e9:.0f} GB of memory and swap; set buffer.capacity below {fits:,} (a run stores at most "
            f"train.total_steps={int(cfg.train.total_steps):,} rows)"
        )


def check_plugins(cfg: DictConfig, entries: dict) -> None:
    """The job's agent, strategy and relabeller load (registry.get's message where one is broken), in
    every job of a sweep as in a solo run: a broken plugin is refused before anything is written,
    not found hours later by its job (and its group). Unknown names are Hydra's to refuse, but for
    env.family, which no config group selects."""
    for kind, name in (
        ("agents", cfg.agent.name),
        ("strategies", cfg.buffer.name),
        ("relabellers", cfg.relabel.name),
        ("families", cfg.env.family),
    ):
        entry = entries[kind].get(str(name))
        if (entry is None and kind == "families") or (entry is not None and (entry.error is not None or entry.cls is None)):
            try:
                registry.get(kind, str(name))
            except KlperbenchError as e:
                raise ConfigError(str(e)) from None


def check_relabelling(cfg: DictConfig, agent_cls: type | None, relabeller: registry.Entry | None) -> None:
    """relabel=NAME's own values, a goal task under it, and n-step targets the agent can take."""
    cls = registry.get("relabellers", str(cfg.relabel.name)) if relabeller is None or relabeller.error else relabeller.cls
    cls.check_config(OmegaConf.to_object(cfg.relabel))
    if cls.relabels and not families.has_goals(OmegaConf.to_container(cfg.env, resolve=True)):
        from klperbench.cli.tasks import goal_presets

        raise ConfigError(
            f"relabel={cfg.relabel.name} relabels goals, and env={cfg.env.name} ({cfg.env.get('id') or cfg.env.get('domain')}) "
            f"has none; the goal tasks: {', '.join('env=' + n for n in goal_presets())} (klperbench-tasks --goals)"
        )


def check_agent_supports(entry: registry.Entry, cfg: DictConfig) -> None:
    """ConfigError where the run asks the agent for what it does not offer (capabilities.check_pairing,
    which `TrainingRun` calls too), naming the agent with its distribution."""
    strategy = registry.discover()["strategies"].get(str(cfg.buffer.name))
    if strategy is None or strategy.error is not None or strategy.cls is None:
        return  # refused as a broken plugin (check_plugins), or unknown (Hydra)
    capabilities.check_pairing(entry.cls, strategy.cls, cfg, agent=f"agent {str(cfg.agent.name)!r} ({entry.distribution})")


def klper_default_keys(cfg: DictConfig) -> list[str]:
    """The buffer keys that still default to the agent's KLPER value (the resolver kb_klper_default)."""
    return [
        key
        for key in ("n_candidates", "sigma")
        if key in cfg.buffer
        and OmegaConf.is_interpolation(cfg.buffer, key)
        and "kb_klper_default" in str(OmegaConf.to_container(cfg.buffer, resolve=False)[key])
    ]


def check_klper_defaults(cfg: DictConfig) -> None:
    """ConfigError naming the keys to set where the agent declares no KLPER defaults (`klper_defaults`)."""
    for key in klper_default_keys(cfg):
        klper_default(key, str(cfg.agent.name))
