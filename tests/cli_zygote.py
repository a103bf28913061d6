"""The `klperbench` console script with its imports done once: a server that forks one process per
command (tests/conftest.py: klperbench_cli).

A console script imports `klperbench.cli.main` and calls `sys.exit(main())`. This server does the first
step once, in a new interpreter started as the console script would be (its folder first on sys.path),
and for each request forks a child that takes the command's working directory, environment, argv and
standard streams (/dev/null, two files), then does the second step and ends as any interpreter ends:
its exit handlers, its exit status, a traceback where an exception goes uncaught. What is saved is the
import (torch, Hydra, klperbench: about 2.5 s of CPU per command on these machines).

Requests are lines of JSON on stdin; each is answered on the file descriptor named by argv[1] (not
stdout, which start-up code may write to) by the child's pid, then by its wait status when it ended.
The server runs one command at a time and ends with its stdin.
"""

import json
import os
import sys
from pathlib import Path

sys.path[0] = str(Path(sys.executable).parent)  # where the console script lives, as `klperbench` has it

from klperbench.cli.main import main  # noqa: E402  (the console script's import)


def _become(request: dict, replies: int) -> None:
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


def serve(replies: int) -> None:
    for line in sys.stdin.buffer:
        request = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _become(request, replies)
        os.write(replies, f"{pid}\n".encode())
        _, status = os.waitpid(pid, 0)
        os.write(replies, f"{status}\n".encode())


if __name__ == "__main__":
    serve(int(sys.argv[1]))
