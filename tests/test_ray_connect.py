"""Joining a Ray address is bounded as a whole: ``ray.init`` itself, not only the probe before it.

An address that accepts TCP and answers the probe's gRPC greeting, but is not a working Ray
cluster, keeps ``ray.init`` retrying without end; :func:`neurofuzzy.sim.sweep_ray.join` gives it up
after its timeout with one ``ConfigError`` line, and SIGTERM or Ctrl-C end the wait. The fake
server here answers the greeting once per connection and then stays silent; no Ray cluster is
started. Waits are on conditions (the server seeing Ray's own connection, the process ending);
:data:`tests.waiting.HANG_GUARD_S` is only a hang guard.
"""
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from neurofuzzy.errors import ConfigError
from neurofuzzy.sim.sweep_ray import join
from tests.waiting import HANG_GUARD_S, wait_until

ROOT = Path(__file__).resolve().parent.parent
#: An empty HTTP/2 SETTINGS frame: what a gRPC server says first, and all this one ever says.
SETTINGS = b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
#: The command line in a child, with the join timeout set (the test hands it in as argv[1]) and Ctrl-C
#: raising ``KeyboardInterrupt`` as Python sets it up when started from a terminal: a test run started
#: in the background of a non-interactive shell hands its children SIGINT ignored, and Python then
#: keeps it ignored (the command line then rightly ignores Ctrl-C too).
EVAL_WITH_JOIN_TIMEOUT = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal (a background job inherits SIG_IGN)
import neurofuzzy.sim.sweep_ray as sweep_ray
sweep_ray.JOIN_TIMEOUT_S = float(sys.argv[1])
from neurofuzzy.app.cli import eval_main
sys.exit(eval_main(sys.argv[2:]))
"""


# ------------------------------------------------------------------ join, with a stand-in for ray
class StuckRay:
    """A stand-in for the ``ray`` module whose ``init`` blocks until released (or raises ``error``)."""

    def __init__(self, error=None):
        self.release = threading.Event()
        self.error = error

    def init(self, **kw):
        if self.error is not None:
            raise self.error
        self.release.wait(HANG_GUARD_S)

    def cluster_resources(self):
        return {"CPU": 3.0}


def test_join_returns_the_cluster_resources_when_ray_init_returns():
    """``ray.init`` that returns: ``join`` gives the resources read after it."""
    ray = StuckRay()
    ray.release.set()
    assert join(ray, "10.0.0.1:6379", HANG_GUARD_S) == {"CPU": 3.0}


def test_join_raises_the_error_of_ray_init_as_it_is():
    """An error of ``ray.init`` reaches the caller unchanged (the backend turns it into its one line)."""
    with pytest.raises(ConnectionError, match="refused by the head"):
        join(StuckRay(ConnectionError("refused by the head")), "10.0.0.1:6379", HANG_GUARD_S)


def test_join_gives_up_a_ray_init_that_does_not_return_with_one_line_naming_the_timeout():
    """``ray.init`` that never returns: a ``ConfigError`` of one line with the address and the timeout."""
    ray = StuckRay()
    try:
        with pytest.raises(ConfigError) as err:
            join(ray, "10.0.0.1:6379", 0.05)
    finally:
        ray.release.set()
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("--ray 10.0.0.1:6379: the address answers, but ray.init did not join a Ray "
                              "cluster there within 0.05 s;") and "--ray local[:N]" in message


#: A child waiting in ``join`` on a ``ray.init`` that never returns, whose SIGINT is handed to another
#: thread (as the kernel may hand a process's signal to any of its threads, Ray's gRPC threads among
#: them): that thread sends it to itself once the main thread waits; exit 130 on ``KeyboardInterrupt``.
SIGINT_ON_ANOTHER_THREAD = """
import signal, sys, threading, time
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal (a background job inherits SIG_IGN)
from neurofuzzy.sim.sweep_ray import join

class Stuck:
    def init(self, **kw):
        threading.Event().wait()

main = threading.main_thread().ident

def in_thread_join():
    frame = sys._current_frames()[main]
    while frame is not None and (frame.f_code.co_name, frame.f_code.co_filename) != ("join", threading.__file__):
        frame = frame.f_back
    return frame is not None

def poke():
    while not in_thread_join():  # the main thread waits for the ray.init thread
        time.sleep(0.001)
    signal.pthread_kill(threading.get_ident(), signal.SIGINT)  # Python's handler runs here, not in the main thread

threading.Thread(target=poke, daemon=True).start()
try:
    join(Stuck(), "10.0.0.1:6379", float(sys.argv[1]))
except KeyboardInterrupt:
    sys.exit(130)
"""


@pytest.mark.slow
def test_ctrl_c_handed_to_another_thread_ends_the_wait():
    """A SIGINT whose handler ran on a thread other than the main one (which only marks it for the main
    thread) still ends ``join``'s wait with ``KeyboardInterrupt``: the join timeout is twice the hang
    guard, so a wait that only the timeout ends fails the test by the guard."""
    proc = subprocess.run([sys.executable, "-c", SIGINT_ON_ANOTHER_THREAD, str(2 * HANG_GUARD_S)], cwd=ROOT,
                          capture_output=True, text=True, timeout=HANG_GUARD_S)  # a hang guard only
    assert proc.returncode == 130, proc.stderr


def test_join_leaves_the_sigterm_disposition_as_it_was():
    """The wait installs no SIGTERM handler, so SIGTERM keeps its action while ``ray.init`` is pending."""
    before = signal.getsignal(signal.SIGTERM)
    ray = StuckRay()
    ray.release.set()
    join(ray, "10.0.0.1:6379", HANG_GUARD_S)
    assert signal.getsignal(signal.SIGTERM) is before


# ------------------------------------------------------------------ the command line against a fake server
class GreetsThenSilent:
    """A TCP server on ``host`` that answers each connection's first bytes with SETTINGS, then says nothing."""

    def __init__(self, host: str):
        self.listener = socket.create_server((host, 0))
        self.host, self.port = host, self.listener.getsockname()[1]
        self.connections = 0
        self.lock = threading.Lock()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.listener.accept()
            except OSError:  # closed
                return
            with self.lock:
                self.connections += 1
            threading.Thread(target=self._greet, args=(conn,), daemon=True).start()

    @staticmethod
    def _greet(conn):
        with conn:
            try:
                if conn.recv(65536):
                    conn.sendall(SETTINGS)
                while conn.recv(65536):
                    pass
            except OSError:
                pass

    def seen(self, n: int):
        """``True`` once ``n`` connections have arrived, else ``None`` (for :func:`wait_until`)."""
        with self.lock:
            return True if self.connections >= n else None

    def close(self):
        self.listener.close()


@pytest.fixture
def fake_head():
    """The fake server on the address Ray itself connects to for this host (Ray maps 127.0.0.1 to it)."""
    ray = pytest.importorskip("ray")
    server = GreetsThenSilent(ray.util.get_node_ip_address())
    yield server
    server.close()


def run_eval(address: str, join_timeout: float, out: Path) -> subprocess.Popen:
    args = ["--scenarios", "paper", "--quick", "--out", str(out), "--ray", address]
    return subprocess.Popen([sys.executable, "-c", EVAL_WITH_JOIN_TIMEOUT, str(join_timeout), *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["", "ray://"])
def test_an_address_that_answers_but_is_not_ray_is_one_error_line_and_exit_2(fake_head, tmp_path, scheme):
    """``--ray HOST:PORT`` or ``ray://HOST:PORT`` where the probe is answered but Ray never is: after the join
    timeout, exit 2 with one ``error:`` line naming it, no traceback, no output written; Ray's own
    connection reached the server (the refusal is the join's, not the probe's)."""
    address = f"{scheme}{fake_head.host}:{fake_head.port}"
    proc = run_eval(address, 0.5, tmp_path / "o")
    _, err = proc.communicate(timeout=HANG_GUARD_S)  # a hang guard only
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, err
    assert lines[0] == (f"error: --ray {address}: the address answers, but ray.init did not join a Ray cluster "
                        f"there within 0.5 s; give the port of a running Ray head (its GCS port, or its client "
                        f"server port for ray://), or --ray local[:N]"), err
    assert fake_head.seen(2), "ray.init never connected to the server"
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig, codes, said", [(signal.SIGTERM, (-signal.SIGTERM, 128 + signal.SIGTERM), ""),
                                              (signal.SIGINT, (130,), "interrupted")])
def test_a_signal_ends_the_wait_inside_ray_init(fake_head, tmp_path, sig, codes, said):
    """While ``ray.init`` waits on an address that never answers like Ray (the join timeout far away), SIGTERM
    ends the process by the signal (143 in a shell) and Ctrl-C with ``interrupted`` and 130, writing nothing."""
    proc = run_eval(f"{fake_head.host}:{fake_head.port}", HANG_GUARD_S, tmp_path / "o")
    wait_until(lambda: fake_head.seen(2), proc, "ray.init's connection to the address (after the probe's)")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=HANG_GUARD_S)  # a hang guard only
    assert proc.returncode in codes, err
    assert err.strip() == said and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()
