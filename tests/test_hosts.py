"""Nothing listens beyond 127.0.0.1 unless asked twice (workbench.net_options).

`sfmwb view` and `sfmwb app` bind 127.0.0.1 by default; a --host other machines could reach
(0.0.0.0, ::, a LAN address) is refused with one line unless --allow-remote is given too, and
then a one-line warning says the server has no authentication. `view --native` binds its data
server on --host as well (Rerun's own default would be 0.0.0.0:9876).

Only loopback traffic here: the refusals are checked with real sockets on 127.0.0.1 (nothing
answers on the port afterwards); the accepted remote host reaches a stand-in for the server,
never a real one, and the only socket bound on 0.0.0.0 is net_options' own bind check, closed
at once. Nothing connects to any other address.
"""

from __future__ import annotations

import argparse
import socket
import struct
import time

import pytest
from support.cli_faults import cli, error_line

from workbench import net_options
from workbench.errors import WorkbenchError
from workbench.recording import viewer


def _rrd(path):
    """A complete, empty recording: the 12-byte header and an end-of-stream message."""
    path.write_bytes(b"RRF2" + bytes(8) + struct.pack("<QQ", 0, 0))
    return path


def _free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _nothing_answers(port: int) -> bool:
    """Whether a connection to 127.0.0.1:port is refused (a server on 0.0.0.0 would take it)."""
    with socket.socket() as s:
        s.settimeout(1.0)
        try:
            s.connect(("127.0.0.1", port))
        except (ConnectionRefusedError, TimeoutError, OSError):
            return True
    return False


class _ServerStarted(AssertionError):
    pass


@pytest.fixture
def no_server(monkeypatch):
    """Any start of a server fails the test (the refusal must come first)."""

    def refuse(*a, **k):
        raise _ServerStarted(f"a server was started: {a} {k}")

    monkeypatch.setattr(viewer, "start_server_process", refuse)
    monkeypatch.setattr(viewer, "start_web_viewer", refuse)
    import workbench.app.server as server

    monkeypatch.setattr(server, "load_inputs", refuse)
    monkeypatch.setattr(server, "WorkbenchApp", refuse)


def _argv(command, tmp_path):
    if command == "view":
        return ["view", str(_rrd(tmp_path / "x.rrd"))]
    if command == "view --native":
        return ["view", str(_rrd(tmp_path / "x.rrd")), "--native"]
    (tmp_path / "data").mkdir()
    return ["app", "--data", str(tmp_path / "data")]


def _has_ipv6_any() -> bool:
    try:
        socket.getaddrinfo("::", 0)
        return socket.has_ipv6
    except OSError:
        return False


REMOTE = ["0.0.0.0", pytest.param("::", marks=pytest.mark.skipif(not _has_ipv6_any(), reason="no IPv6"))]


@pytest.mark.parametrize("host", REMOTE)
@pytest.mark.parametrize("command", ["view", "view --native", "app"])
def test_a_host_beyond_this_machine_is_refused_without_allow_remote(
    capsys, tmp_path, no_server, command, host
):
    port = _free_loopback_port()
    port_option = ["--grpc-port" if command == "view --native" else "--port", str(port)]
    t0 = time.monotonic()
    code, out, err = cli(capsys, *_argv(command, tmp_path), "--host", host, *port_option)
    assert time.monotonic() - t0 < 10
    assert code == 2, (out, err)
    line = error_line(err)
    assert line.startswith(f"error: --host {host}: refused: it would serve beyond this machine"), line
    assert "no authentication" in line and "--allow-remote" in line
    assert err.strip() == line and out == ""  # one line, no warning, no URL
    assert _nothing_answers(port)


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "127.0.0.2"])
def test_loopback_hosts_need_no_flag(host):
    args = argparse.Namespace(host=host, allow_remote=False)
    warned = []
    assert net_options.serving_host(args, warn=warned.append) == host
    assert warned == []


class _FakeViewer:
    """Stands in for the Rerun web viewer: records its host, then ends like Ctrl-C."""

    hosts: list[str] = []

    def __init__(self, path, host, web_port=None, grpc_port=None):
        _FakeViewer.hosts.append(host)
        self.process = None

    def wait_ready(self):
        raise KeyboardInterrupt

    def stop(self):
        return 0


def test_view_with_allow_remote_warns_once_that_there_is_no_authentication(capsys, tmp_path, monkeypatch):
    _FakeViewer.hosts = []
    monkeypatch.setattr(viewer, "start_web_viewer", _FakeViewer)
    code, out, err = cli(capsys, *_argv("view", tmp_path), "--host", "0.0.0.0", "--allow-remote")
    assert code == 0, err
    assert _FakeViewer.hosts == ["0.0.0.0"]  # the server would bind what was asked, not more
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("warning: --host 0.0.0.0 with --allow-remote: other machines can connect")
    assert "no authentication" in lines[0]


def test_app_with_allow_remote_warns_and_binds_the_host_it_was_given(capsys, tmp_path, monkeypatch):
    import workbench.app.server as server

    seen = {}

    class FakeApp:
        def __init__(self, inputs, host, port):
            seen.update(host=host, port=port)

        def start(self):
            return self

    monkeypatch.setattr(server, "load_inputs", lambda config: config)
    monkeypatch.setattr(server, "WorkbenchApp", FakeApp)
    monkeypatch.setattr(server, "serve", lambda app, ready=None: None)
    code, out, err = cli(
        capsys, *_argv("app", tmp_path), "--host", "0.0.0.0", "--allow-remote", "--port", "0"
    )
    assert code == 0, err
    assert seen == {"host": "0.0.0.0", "port": 0}
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warnings) == 1 and "no authentication" in warnings[0]
    assert not [ln for ln in err.splitlines() if "error" in ln]


class _FakeProcess:
    def wait(self, timeout=None):
        return 0

    def poll(self):
        return 0


@pytest.fixture
def native_start(monkeypatch):
    """The commands `view --native` would start (nothing is started)."""
    started = []

    def start(cmd, **popen):
        started.append(cmd)
        return _FakeProcess()

    monkeypatch.setattr(viewer, "start_server_process", start)
    monkeypatch.setattr(viewer, "stop_process_group", lambda p, timeout=5.0: 0)
    return started


def _after(cmd, flag):
    return cmd[cmd.index(flag) + 1]


def test_view_native_binds_its_data_server_on_host_and_grpc_port(capsys, tmp_path, native_start):
    port = _free_loopback_port()
    code, _, err = cli(capsys, *_argv("view --native", tmp_path), "--grpc-port", str(port))
    assert code == 0, err
    (cmd,) = native_start
    assert cmd[0].endswith("rerun") or cmd[1:3] == ["-m", "rerun"]
    assert str(tmp_path / "x.rrd") in cmd
    assert _after(cmd, "--bind") == "127.0.0.1" and _after(cmd, "--port") == str(port)


def test_view_native_takes_a_free_loopback_port_by_default(capsys, tmp_path, native_start):
    code, _, err = cli(capsys, *_argv("view --native", tmp_path), "--host", "localhost")
    assert code == 0, err
    (cmd,) = native_start
    assert _after(cmd, "--bind") == "localhost"
    port = int(_after(cmd, "--port"))
    assert port != 9876 and 0 < port < 65536  # not Rerun's fixed default


def test_view_native_with_allow_remote_binds_the_remote_host_and_warns(capsys, tmp_path, native_start):
    code, _, err = cli(capsys, *_argv("view --native", tmp_path), "--host", "0.0.0.0", "--allow-remote")
    assert code == 0, err
    (cmd,) = native_start
    assert _after(cmd, "--bind") == "0.0.0.0"
    assert [ln for ln in err.splitlines() if ln.startswith("warning:")][0].endswith(
        "(anyone who reaches the port sees what it serves)"
    )


def test_view_native_refuses_a_web_port_and_a_taken_grpc_port(capsys, tmp_path, native_start):
    code, _, err = cli(capsys, *_argv("view --native", tmp_path), "--port", "8000")
    assert code == 2 and "--port 8000: the web viewer's HTTP port" in error_line(err)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, _, err = cli(capsys, *_argv("view --native", tmp_path), "--grpc-port", str(port))
    assert code == 2 and f"--grpc-port {port}: 127.0.0.1:{port} is already in use" in error_line(err)
    assert native_start == []


def test_a_host_that_does_not_resolve_is_one_line_before_the_loopback_question():
    args = argparse.Namespace(host="not a host", allow_remote=False)
    with pytest.raises(WorkbenchError, match="--host not a host: cannot resolve it"):
        net_options.serving_host(args)
