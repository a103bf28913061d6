"""What the reported runs were trained with and on, from each run's status.json ("versions",
"machine"): one note when they agree, a CAUTION naming each difference when they do not.

Versions matter for the returns (a line trained with another torch or MuJoCo may differ for that
reason, not its strategy); the machine matters for steps/s only, which compare within one CPU model.
"""

from __future__ import annotations

from collections import Counter

from klperbench.report.collect import SavedRun


def _counted(values: Counter) -> str:
    return ", ".join(f"{v} ({n} run{'s' * (n != 1)})" for v, n in values.most_common())


def _machine(m: dict) -> str:
    cores = f", {m['cores']} cores" if m.get("cores") else ""
    gpu = f", {m['gpu']}" if m.get("gpu") else ""
    return f"{m.get('cpu', 'unknown CPU')}{cores}{gpu}"


def provenance_notes(runs: list[SavedRun]) -> list[str]:
    """Notes on the versions and machines of `runs` (the finished ones: those the numbers rest on)."""
    if not runs:
        return []
    known = [r for r in runs if "versions" in r.provenance]
    notes = []
    if len(known) < len(runs):
        notes.append(
            f"{len(runs) - len(known)} of {len(runs)} finished runs recorded no versions or machine "
            "(trained before klperbench wrote them into status.json)."
        )
    if not known:
        return notes
    libraries = list(dict.fromkeys(k for r in known for k in r.provenance["versions"]))
    differing = {lib: Counter(str(r.provenance["versions"].get(lib, "not recorded")) for r in known) for lib in libraries}
    same = [f"{lib} {next(iter(c))}" for lib, c in differing.items() if len(c) == 1]
    split = [f"{lib} {_counted(c)}" for lib, c in differing.items() if len(c) > 1]
    machines = Counter(_machine(r.provenance.get("machine", {})) for r in known)
    where = f" on {next(iter(machines))}" if len(machines) == 1 else ""
    if same or where:
        notes.append(f"Trained{' with ' + ', '.join(same) if same else ''}{where}.")
    if split:
        notes.append(
            f"CAUTION: the runs were trained with different versions: {'; '.join(split)}. A difference between "
            "lines may then come from the code, not the strategy."
        )
    if len(machines) > 1:
        notes.append(f"The runs come from {len(machines)} machines: {_counted(machines)}; steps/s compare only within one.")
    return notes


def line_provenance(lines) -> list[dict]:
    """Per line: the precision its runs trained in, the klperbench and torch versions (and any plugin's),
    and the CPUs, each value with its run count where the runs differ."""
    rows = []
    for line in lines:
        done = line.finished
        if not done:
            continue
        versions = Counter(
            ", ".join(
                f"{k} {v}" for k, v in r.provenance.get("versions", {}).items() if k in ("klperbench", "torch") or k.startswith("plugin ")
            )
            or "not recorded"
            for r in done
        )
        rows.append(
            {
                "task": line.task,
                "line": line.label,
                "precision": _counted(Counter(str(r.config.get("precision", "fp32")) for r in done)),
                "versions": _counted(versions),
                "machine": _counted(
                    Counter(_machine(r.provenance["machine"]) if "machine" in r.provenance else "not recorded" for r in done)
                ),
            }
        )
    return rows
