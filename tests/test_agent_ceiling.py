"""The ceiling on --agents (swarm.limits): derived from the machine's memory and process
limits, refused with exit 2 and the reason, skipped with --force."""

from __future__ import annotations

import pytest

from cli_support import run_swarm
from swarm.errors import UsageError
from swarm.limits import (
    AGENT_PROCESS_MB,
    AGENT_THREADS,
    EVAL_BYTES_PER_AGENT,
    FILE_RESERVE,
    METRICS_AGENT_LIMIT,
    Machine,
    ceiling,
    check_agents,
)

GB = 10**9


def test_each_command_s_ceiling_is_its_tightest_resource():
    roomy = Machine(available_bytes=2000 * GB, threads_left=10**6, open_files=10**6)
    assert ceiling("launch", roomy).agents == METRICS_AGENT_LIMIT == 13_981  # the protocol's
    assert ceiling("world", roomy).agents == METRICS_AGENT_LIMIT
    assert ceiling("eval", roomy).agents == 1000 * GB // EVAL_BYTES_PER_AGENT
    # 24 GB available: half of it, 12 GB, in agent processes of 30 MB is 400 of them
    assert ceiling("launch", Machine(24 * GB, 10**6, 10**6)).agents == int(12 * GB // (AGENT_PROCESS_MB * 1e6)) == 400
    threads = ceiling("launch", Machine(64 * GB, 1200, 10**6))
    assert threads.agents == 1200 // AGENT_THREADS == 100 and "threads" in threads.reason
    files = ceiling("launch", Machine(64 * GB, 10**6, 1024))
    assert files.agents == 1024 - FILE_RESERVE and "ulimit -n" in files.reason
    assert ceiling("launch", Machine(None, None, None)).agents == METRICS_AGENT_LIMIT
    assert ceiling("agent", Machine(24 * GB, 10**6, 1024)).agents == 400  # no router here
    assert ceiling("plot") is None


def test_above_the_ceiling_is_a_usage_error_naming_the_reason_unless_forced():
    small = Machine(available_bytes=2 * GB, threads_left=10**6, open_files=10**6)
    check_agents("launch", 33, machine=small)  # 1 GB / 30 MB = 33
    with pytest.raises(UsageError, match=r"--agents 34 is more than `swarm launch` can run on this "
                                         r"machine: at most 33, since one agent process takes about 30 MB"):
        check_agents("launch", 34, machine=small)
    check_agents("launch", 10**6, force=True, machine=small)


@pytest.mark.parametrize("command", ["launch", "eval", "world"])
def test_a_million_agents_is_refused_at_once_with_the_reason(tmp_path, command):
    agents = 10**6 if command != "eval" else 10**9
    ran = run_swarm(command, "--scenario", "random", "--agents", str(agents), cwd=tmp_path, timeout=60)
    assert ran.returncode == 2, ran.stderr
    assert f"--agents {agents:,} is more than `swarm {command}` can run on this machine" in ran.stderr
    assert "--force" in ran.stderr and "Traceback" not in ran.stderr
    assert not list(tmp_path.iterdir())  # nothing was started or written


def test_agent_ids_beyond_the_ceiling_start_nothing(tmp_path):
    ran = run_swarm("agent", "--ids", "0-999999", cwd=tmp_path, timeout=60)
    assert ran.returncode == 2 and "--ids 0-999999: agents 1,000,000 is more than `swarm agent` can run" in ran.stderr


def test_force_is_an_option_of_the_run_commands(tmp_path):
    ran = run_swarm("eval", "--scenario", "swap", "--agents", "3", "--force", "--headless",
                    "--out", tmp_path / "run", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
