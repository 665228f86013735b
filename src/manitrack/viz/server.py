"""A meshcat server (``ZMQWebSocketBridge``) on 127.0.0.1 only that exits once the process
that started it is gone, whatever ended it (docs/replay.md). :func:`start` launches it.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import select
import subprocess
import sys
import time

HOST = "127.0.0.1"

__all__ = ["HOST", "start"]


def start(timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """Start a loopback meshcat server for this process; return (process, zmq_url, web_url).

    A server that prints no URLs within ``timeout`` [s] is killed and refused with a RuntimeError.
    """
    command = [sys.executable, "-u", "-m", "manitrack.viz.server", "--parent", str(os.getpid())]
    # unbuffered pipes: what select sees waiting is all the server printed, none in our buffer
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    deadline = time.monotonic() + timeout
    urls = {}
    try:
        while len(urls) < 2:
            if not select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))[0]:
                raise RuntimeError(
                    f"the meshcat server printed no URLs within {timeout:g} s and was killed; run "
                    "'python -m manitrack.viz.server --parent $$' in a shell to see where it "
                    "hangs (it prints zmq_url= and web_url= at once)")
            line = proc.stdout.readline()
            if not line:  # the end of its output: it exited
                err = proc.stderr.read().decode("utf-8", "replace")
                raise RuntimeError(f"the meshcat server exited at start: {err[-1000:]}")
            key, _, value = line.decode("utf-8", "replace").strip().partition("=")
            if key in ("zmq_url", "web_url"):
                urls[key] = value
    except BaseException:
        with proc:  # closes both pipes and waits
            proc.kill()
        raise
    return proc, urls["zmq_url"], urls["web_url"]


def _main(argv=None) -> None:
    import tornado.ioloop
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent", type=int, required=True, help="exit when this pid is gone")
    args = parser.parse_args(argv)

    class LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            app.listen = functools.partial(app.listen, address=HOST)
            return app

    bridge = LoopbackBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def parent_gone() -> None:
        if os.getppid() != args.parent:  # re-parented: the command that started us ended
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(parent_gone, 100).start()  # [ms]
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


if __name__ == "__main__":
    _main()
