"""Open a recording in the rerun viewer of the pinned version (the `rerun` binary of rerun-sdk).

    python -m viz.play episode.rrd                # native viewer; web viewer when there is no display
    python -m viz.play episode.rrd --web          # always serve the web viewer, print its address
    python -m viz.play episode.rrd --web --bind 0.0.0.0 --port 9090   # reachable from other machines

Without a display (no DISPLAY / WAYLAND_DISPLAY on Linux) it serves the web viewer over HTTP and
prints the address to open in a browser (on a remote machine: `ssh -L 9090:localhost:9090 -L
9876:localhost:9876 host`, then open the printed address locally). Ctrl-C stops it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path


def rerun_binary() -> Path:
    """The viewer binary that ships with the installed rerun-sdk (so it reads this SDK's files).

    Raises:
        RuntimeError: it is missing (a broken install).
    """
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun" + (".exe" if sys.platform.startswith("win") else ""))
    if not exe.is_file():
        raise RuntimeError(f"the rerun viewer binary is missing at {exe}; reinstall rerun-sdk (pip install rerun-sdk==0.41.0)")
    return exe


def has_display() -> bool:
    """Whether a native window can open here."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_recording(path: Path) -> None:
    """Raises ValueError unless ``path`` is a readable ``.rrd`` with a recording in it."""
    import rerun as rr

    if not path.is_file():
        raise ValueError(f"{str(path)!r} does not exist; record one with: python -m viz.record out={path}")
    try:
        reader = rr.chunk.RrdReader(path)
        if not reader.recordings():
            raise ValueError(f"{str(path)!r} holds no recording")
    except RuntimeError as err:
        raise ValueError(f"{str(path)!r} is not a readable .rrd file ({str(err).splitlines()[0]})") from None


def viewer_command(path: Path, web: bool, bind: str, port: int, grpc_port: int) -> list[str]:
    exe = str(rerun_binary())
    if not web:
        return [exe, str(path)]
    return [exe, "--web-viewer", "--bind", bind, "--web-viewer-port", str(port), "--port", str(grpc_port), str(path)]


def web_address(bind: str, port: int, grpc_port: int) -> str:
    host = "localhost" if bind in ("0.0.0.0", "::", "127.0.0.1") else bind
    return f"http://{host}:{port}/?url=rerun%2Bhttp%3A%2F%2F{host}%3A{grpc_port}%2Fproxy"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m viz.play", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, help="the .rrd to open (from python -m viz.record)")
    p.add_argument("--web", action="store_true", help="serve the web viewer even when a display is available")
    p.add_argument("--bind", default="127.0.0.1", help="address the web and gRPC servers listen on (default 127.0.0.1; "
                                                      "0.0.0.0 for other machines)")
    p.add_argument("--port", type=int, default=9090, help="web viewer HTTP port (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port the web viewer streams from (default 9876)")
    p.add_argument("--dry-run", action="store_true", help="print the viewer command and address, and exit")
    a = p.parse_args(argv)
    try:
        check_recording(a.recording)
        web = a.web or not has_display()
        cmd = viewer_command(a.recording, web, a.bind, a.port, a.grpc_port)
    except (ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if web:
        why = "" if a.web else " (no display found)"
        print(f"serving the web viewer{why}; open {web_address(a.bind, a.port, a.grpc_port)}", flush=True)
    print("$ " + " ".join(cmd), flush=True)
    if a.dry_run:
        return 0
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
