"""klperbench: experience-replay strategies for off-policy actor-critic agents (TD3, DDPG, SAC), benchmarked."""

import functools

__version__ = "0.1.0"


LIBRARIES = ("torch", "gymnasium", "mujoco", "hydra-core", "rerun-sdk")


def library_versions() -> dict[str, str]:
    """klperbench's version, Python's and those of the libraries a run's numbers depend on (and the
    plugins'), read once per process: the scan of every installed distribution takes tens of
    milliseconds, and a run writes them into status.json at every flush. `registry.discover(refresh=True)`
    reads them again."""
    return dict(_library_versions())


@functools.cache
def _library_versions() -> tuple[tuple[str, str], ...]:
    import platform
    from importlib import metadata

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    return tuple(
        {"klperbench": __version__, "python": platform.python_version(), **{d: version(d) for d in LIBRARIES}, **plugin_versions()}.items()
    )


def plugin_versions() -> dict[str, str]:
    """{"plugin <distribution>": version} of every installed package other than klperbench that declares
    strategies, agents, relabellers or task families (its code can be in a run, and a report says which
    version trained it)."""
    from importlib import metadata

    out = {}
    for group in ("klperbench.strategies", "klperbench.agents", "klperbench.relabellers", "klperbench.families"):
        for ep in metadata.entry_points(group=group):
            dist = getattr(ep, "dist", None)
            if dist is not None and dist.metadata["Name"] != "klperbench":
                out[f"plugin {dist.metadata['Name']}"] = dist.version
    return dict(sorted(out.items()))


def version_line() -> str:
    """`klperbench --version`: this package's version and those of the libraries a run's numbers depend on."""
    versions = library_versions()
    return f"klperbench {__version__} (" + ", ".join(f"{d} {versions[d]}" for d in LIBRARIES) + ")"
