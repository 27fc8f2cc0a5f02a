"""A Python client reads the error code and the field at fault of a failed call with
the standard status helpers (grpc_status.rpc_status.from_call, ErrorInfo, BadRequest),
against the kit's own server and against Navi's Rust simulator (``navi-sim serve``,
``NAVI_SIM_BIN``, see ``conftest.repo_binary``)."""

from __future__ import annotations

import os
import socket
import subprocess
import time

import grpc
import pytest
from google.rpc import error_details_pb2
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_status import rpc_status

from conftest import FakeWorld, repo_binary
from navi_adapter.proto import common_pb2, env_grpc, env_pb2
from navi_adapter.server import start



def read_error(err: grpc.RpcError):
    """(code, reason, domain, field) with the standard helpers only."""
    st = rpc_status.from_call(err)
    assert st is not None, f"no grpc-status-details-bin on {err.code()}: {err.details()}"
    assert st.code == err.code().value[0] and st.message == err.details()
    reason = domain = None
    fields = []
    for any_ in st.details:
        if any_.Is(error_details_pb2.ErrorInfo.DESCRIPTOR):
            info = error_details_pb2.ErrorInfo()
            assert any_.Unpack(info)
            reason, domain = info.reason, info.domain
        elif any_.Is(error_details_pb2.BadRequest.DESCRIPTOR):
            bad = error_details_pb2.BadRequest()
            assert any_.Unpack(bad)
            fields += [v.field for v in bad.field_violations]
    return err.code(), reason, domain, fields


def check_contract(env: env_grpc.EnvironmentStub):
    with pytest.raises(grpc.RpcError) as e:
        env.Reset(env_pb2.ResetRequest(split="nope", episode_id="1"), timeout=30)
    assert read_error(e.value) == (grpc.StatusCode.NOT_FOUND, "unknown_split", "navi.v1", ["split"])

    with pytest.raises(grpc.RpcError) as e:
        env.Step(env_pb2.StepRequest(session_id="no-such-session", action=common_pb2.ACTION_MOVE_FORWARD), timeout=30)
    assert read_error(e.value) == (grpc.StatusCode.NOT_FOUND, "unknown_session", "navi.v1", ["session_id"])

    with pytest.raises(grpc.RpcError) as e:
        env.Step(env_pb2.StepRequest(session_id="no-such-session", action=common_pb2.ACTION_UNSPECIFIED), timeout=30)
    code, reason, domain, fields = read_error(e.value)
    assert (code, domain, fields) == (grpc.StatusCode.INVALID_ARGUMENT, "navi.v1", ["action"])


def test_kit_server_error_model():
    running = start(FakeWorld, "127.0.0.1:0")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{running.port}") as ch:
            check_contract(env_grpc.EnvironmentStub(ch))
    finally:
        running.stop(grace=None)


class BrokenWorld(FakeWorld):
    """A world whose step fails with a message that must not reach clients."""

    def step(self, action):
        raise RuntimeError("/home/lab/secret/scene.glb: GL_OUT_OF_MEMORY")


def test_a_failing_world_is_internal_without_its_details():
    running = start(BrokenWorld, "127.0.0.1:0")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{running.port}") as ch:
            env = env_grpc.EnvironmentStub(ch)
            r = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1"), timeout=30)
            with pytest.raises(grpc.RpcError) as e:
                env.Step(env_pb2.StepRequest(session_id=r.session_id, action=common_pb2.ACTION_MOVE_FORWARD), timeout=30)
    finally:
        running.stop(grace=None)
    code, reason, domain, _ = read_error(e.value)
    assert (code, reason, domain) == (grpc.StatusCode.INTERNAL, "internal", "navi.v1")
    assert "secret" not in e.value.details() and "GL_OUT" not in e.value.details(), e.value.details()
    assert "Step" in e.value.details() and "RuntimeError" in e.value.details()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def navi_sim():
    path = repo_binary("navi-sim", "NAVI_SIM_BIN")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("NAVI_")}
    env["NAVI_SIM_LISTEN"] = f"127.0.0.1:{port}"
    proc = subprocess.Popen([path, "serve"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    health = health_pb2_grpc.HealthStub(ch)
    deadline = time.monotonic() + 60
    try:
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"navi-sim exited {proc.returncode}: {proc.stderr.read().decode()[-2000:]}")
            try:
                r = health.Check(health_pb2.HealthCheckRequest(service="navi.v1.Environment"), timeout=2)
                if r.status == health_pb2.HealthCheckResponse.SERVING:
                    break
            except grpc.RpcError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("navi-sim did not become SERVING within 60 s")
            time.sleep(0.2)
        yield env_grpc.EnvironmentStub(ch)
    finally:
        ch.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_navi_sim_error_model(navi_sim):
    check_contract(navi_sim)
