"""The default run (CSV and wandb offline) opens no network connection."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest
from conftest import TINY_ENVPOOL

RUN = TINY_ENVPOOL  # with the default loggers: CSV and offline wandb
LOOPBACK = ("127.", "::1", "localhost")

AUDIT_HOOK = """
import os, sys
with open(os.environ["NET_LOG"], "a") as log:
    log.write(f"hook loaded in {os.getpid()}\\n")
def _record(event, args):
    sends = ("socket.connect", "socket.sendto")
    target = args[0] if event == "socket.getaddrinfo" else args[1] if event in sends else None
    host = target[0] if isinstance(target, tuple) else target if event == "socket.getaddrinfo" else None
    if host is not None:  # an IP host or a name to resolve; Unix socket paths are local
        with open(os.environ["NET_LOG"], "a") as log:
            log.write(f"{event} {host!r}\\n")
sys.addaudithook(_record)
"""


@pytest.mark.slow
def test_the_default_run_connects_to_no_network_address(tmp_path):
    """Traced with strace where it exists (every process, wandb's Go service too), else with a Python audit
    hook in every Python process of the run."""
    run, log = tmp_path / "run", tmp_path / "net.log"
    command = [sys.executable, "-m", "safedrive.train", *RUN, f"hydra.run.dir={run}"]
    env = {**os.environ, "WANDB_SILENT": "true", "NET_LOG": str(log)}
    env.pop("WANDB_MODE", None)
    strace = shutil.which("strace")
    if strace:
        # --seccomp-bpf: the traced process stops only at the traced calls, not at every system call
        command = [strace, "-f", "--seccomp-bpf", "-qq", "-e", "trace=connect,sendto,sendmsg", "-o", str(log), *command]
    else:
        (tmp_path / "hook").mkdir()
        (tmp_path / "hook" / "sitecustomize.py").write_text(AUDIT_HOOK)
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "hook"), env.get("PYTHONPATH", "")])
    result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert any((run / "wandb").glob("offline-run-*/*.wandb")) and (run / "checkpoint.pt").is_file()
    text = log.read_text() if log.exists() else ""
    if strace:
        addresses = re.findall(
            r"sa_family=AF_INET6?, [^}]*?(?:inet_addr\(\"([^\"]+)\"\)|inet_pton\(AF_INET6, \"([^\"]+)\")", text
        )
        remote = [a or b for a, b in addresses if not (a or b).startswith(LOOPBACK)]
        assert "connect(" in text  # the trace saw the run's own local sockets (wandb's service)
    else:
        assert "hook loaded" in text  # the hook ran in the run's processes
        events = [line for line in text.splitlines() if line.startswith("socket.")]
        remote = [line for line in events if not any(h in line for h in LOOPBACK)]
    dns = re.findall(r"sin6?_port=htons\(53\)", text) if strace else []  # name lookups, to any resolver
    assert remote == [] and dns == [], (remote, dns)
