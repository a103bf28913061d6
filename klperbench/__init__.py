"""klperbench: experience-replay strategies for deterministic actor-critic agents, benchmarked."""

__version__ = "0.1.0"


def version_line() -> str:
    """`klperbench --version`: this package's version and those of the libraries a run's numbers depend on."""
    from importlib import metadata

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    libraries = ("torch", "gymnasium", "mujoco", "hydra-core", "rerun-sdk")
    return f"klperbench {__version__} (" + ", ".join(f"{d} {version(d)}" for d in libraries) + ")"
