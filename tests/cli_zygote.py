"""A console script (`klperbench`, `klperbench-report`, `klperbench-tasks`) with its imports done once: a
server that forks one process per command (tests/conftest.py: console_script, klperbench_cli).

    python tests/cli_zygote.py REPLY_FD MODULE:FUNCTION        (klperbench.cli.main:main for `klperbench`)

A console script imports its module (`klperbench.cli.main`) and calls `sys.exit(main())`. This server does the first
step once, in a new interpreter started as the console script would be (its folder first on sys.path),
and for each request forks a child that takes the command's working directory, environment, argv and
standard streams (/dev/null, two files), then does the second step and ends as any interpreter ends:
its exit handlers, its exit status, a traceback where an exception goes uncaught. What is saved is the
import (torch, Hydra, klperbench; importing torch alone took 2.6 CPU-s in benchmarks/startup.py's run
of 2026-12-25).

Requests are lines of JSON on stdin; each is answered on the file descriptor named by argv[1] (not
stdout, which start-up code may write to) by the child's pid, then by its wait status when it ended.
The server runs one command at a time and ends with its stdin.
"""

import importlib
import json
import os
import sys
from pathlib import Path


def _become(request: dict, replies: int, main) -> None:
    """In the child: the command's process, up to the console script's call of main()."""
    os.close(replies)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    for fd, path, flags in ((0, os.devnull, os.O_RDONLY), (1, request["stdout"], os.O_WRONLY), (2, request["stderr"], os.O_WRONLY)):
        opened = os.open(path, flags)
        os.dup2(opened, fd)
        os.close(opened)
    sys.argv = [request["executable"], *request["args"]]
    sys.exit(main())  # leaves through the interpreter's own end, as the console script does


def serve(replies: int, entry_point: str) -> None:
    sys.path[0] = str(Path(sys.executable).parent)  # where the console script lives, as the script has it
    module, _, function = entry_point.partition(":")
    main = getattr(importlib.import_module(module), function)  # the console script's import
    for line in sys.stdin.buffer:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _become(request, replies, main)
        os.write(replies, f"{pid}\n".encode())
        _, status = os.waitpid(pid, 0)
        os.write(replies, f"{status}\n".encode())


if __name__ == "__main__":
    serve(int(sys.argv[1]), sys.argv[2])
