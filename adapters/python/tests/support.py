"""What the Python client's tests share: where the binaries are, and
`ctrail serve` as a subprocess with an iceoryx2 prefix and root of its
own (so tests never meet each other's planner)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PYTHON_DIR = HERE.parent
ROOT = PYTHON_DIR.parents[1]
sys.path.insert(0, str(PYTHON_DIR))

# Only a hung process takes this long.
HUNG = 180.0


def binary(name: str) -> str:
    """A ctrail binary from $CTRAIL_BIN_DIR (default target/debug)."""
    path = Path(os.environ.get("CTRAIL_BIN_DIR", ROOT / "target" / "debug")) / name
    if not path.exists():
        raise FileNotFoundError(f"{path}: build it (cargo build -p ctrail-host -p ctrail-controller)")
    return str(path)


class Namespace:
    """An iceoryx2 prefix and root folder for one test; removes its files."""

    def __init__(self, tag: str):
        self.prefix = f"ctrailpy{os.getpid()}{tag}_"
        self.dir = Path(tempfile.mkdtemp(prefix=f"ctrail-py-{tag}-"))
        self.root = str(self.dir / "iceoryx2") + "/"

    def ipc_flags(self) -> list[str]:
        return ["--ipc-prefix", self.prefix, "--ipc-root", self.root]

    def close(self) -> None:
        for name in os.listdir("/dev/shm"):
            if name.startswith(self.prefix):
                try:
                    os.remove(os.path.join("/dev/shm", name))
                except OSError:
                    pass
        shutil.rmtree(self.dir, ignore_errors=True)


class Serve:
    """`ctrail serve` with the namespace's prefix and root, its output
    lines collected; stopped with SIGTERM (it must exit 0)."""

    def __init__(self, ns: Namespace, *flags: str):
        self.proc = subprocess.Popen([binary("ctrail"), "serve", *ns.ipc_flags(), *flags],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=self._collect, daemon=True).start()
        self.wait_for(lambda l: l.startswith("ipc "), "its node")

    def _collect(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pred, what: str) -> None:
        start = time.monotonic()
        while not any(pred(l) for l in list(self.lines)):
            if self.proc.poll() is not None or time.monotonic() - start > HUNG:
                raise AssertionError(f"ctrail serve: no {what}; output:\n" + "\n".join(self.lines))
            time.sleep(0.02)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout=HUNG)
        self.proc.stdout.close()
        if code != 0:
            raise AssertionError(f"ctrail serve exited {code}:\n" + "\n".join(self.lines))


def run(command: list[str]) -> subprocess.CompletedProcess:
    done = subprocess.run(command, capture_output=True, text=True, timeout=HUNG)
    if done.returncode != 0:
        raise AssertionError(f"{command} exited {done.returncode}:\n{done.stdout}\n{done.stderr}")
    return done
