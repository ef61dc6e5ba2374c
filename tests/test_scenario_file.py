"""Scenario files: the shipped examples, and every kind of bad input refused saying where."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rlorca.obstacle_scenarios import OBSTACLE_SCENARIOS
from rlorca.scenarios import make_scenario

from swarm.errors import UsageError
from swarm.scenario_file import read_scenario_file, scenario_to_toml

ROOT = Path(__file__).resolve().parent.parent

GOOD = """\
name = "pillars"
max_time = 60.0

[defaults]
dynamics = "bicycle"
radius = 0.25

[[obstacles]]
vertices = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]

[[agents]]
start = [-8.0, 0.5, 0.0]
goal = [8.0, 0.5]
dynamics = "unicycle"
radius = 0.3

[[agents]]
start = [8.0, -0.5, 3.14, 0.5]
goal = [-8.0, -0.5]
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", OBSTACLE_SCENARIOS)
def test_the_shipped_files_are_the_built_in_scenarios(name):
    read = read_scenario_file(ROOT / "scenarios" / f"{name}.toml").scenario
    built = make_scenario(name)
    np.testing.assert_array_equal(read.starts, built.starts)
    np.testing.assert_array_equal(read.goals, built.goals)
    assert read.max_time == built.max_time and read.name == name
    assert [p.to_list() for p in read.obstacles] == [p.to_list() for p in built.obstacles]


@pytest.mark.parametrize("name, agents, polygons", [("pillars", 12, 12), ("l-corridor", 6, 2)])
def test_the_hand_written_example_maps_read_and_every_agent_has_a_route(name, agents, polygons):
    # scenarios/pillars.toml and scenarios/l-corridor.toml (docs/obstacles.md's held-out
    # maps): they pass every layout check (routes included) and take the default time limit.
    from rlorca.routes import plan_routes, route_length

    read = read_scenario_file(ROOT / "scenarios" / f"{name}.toml").scenario
    assert read.name == name and read.agents == agents and len(read.obstacles) == polygons
    routes = plan_routes(read.obstacle_map, read.starts, read.goals, 0.25)
    longest = max(route_length(s, r) for s, r in zip(read.starts, routes))
    assert read.max_time == np.ceil(2.0 * longest + 20.0)


def test_the_contract_example_reads_with_defaults_and_overrides(tmp_path):
    read = read_scenario_file(write(tmp_path, GOOD))
    assert read.dynamics == ("unicycle", "bicycle") and read.radii == (0.3, 0.25)
    np.testing.assert_array_equal(read.scenario.starts, [[-8, 0.5, 0, 0], [8, -0.5, 3.14, 0.5]])
    assert read.scenario.max_time == 60.0 and len(read.scenario.obstacles) == 1


def test_without_max_time_the_route_sets_the_limit(tmp_path):
    # Around the 2 m square from (-8, 0.5) to (8, 0.5) at radius 0.3 (+0.1 m clearance):
    # about 16.2 m at 1 m/s, twice that plus 20 s, rounded up.
    read = read_scenario_file(write(tmp_path, GOOD.replace("max_time = 60.0\n", "")))
    assert read.scenario.max_time == 53.0


def test_writing_and_reading_back_is_exact(tmp_path):
    built = make_scenario("crossing", agents=7, spacing=2.7)
    read = read_scenario_file(write(tmp_path, scenario_to_toml(built, comment="a\nb"))).scenario
    np.testing.assert_array_equal(read.starts, built.starts)
    np.testing.assert_array_equal(read.goals, built.goals)


@pytest.mark.parametrize("change, message", [
    (("[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]", "[1.0, -1.0]]"), r"obstacles\[0\]\.vertices \(the 1st \[\[obstacles\]\]\): a polygon needs at least 3 vertices, got 2"),
    (("[1.0, 1.0], [-1.0, 1.0]]", "[-1.0, 1.0], [1.0, 1.0]]"), r"obstacles\[0\]\.vertices .*: the polygon intersects itself: edge 1"),
    (("start = [-8.0, 0.5, 0.0]", "start = [0.0, 0.5, 0.0]"), r"agents\[0\]\.start .*: \(0, 0.5\) is inside obstacles\[0\]"),
    (("goal = [8.0, 0.5]", "goal = [1.2, 0.5]"), r"agents\[0\]\.goal .*: \(1.2, 0.5\) is 0.1 m into obstacles\[0\]"),
    (("start = [8.0, -0.5, 3.14, 0.5]", "start = [-8.0, 0.0, 3.14, 0.5]"), r"agents\[1\]\.start \(the 2nd \[\[agents\]\]\): \(-8, 0\) overlaps agents\[0\]\.start by 0.05 m"),
    (("goal = [-8.0, -0.5]", "goal = [8.0, 0.0]"), r"agents\[1\]\.goal .*: \(8, 0\) overlaps agents\[0\]\.goal"),
    (("goal = [8.0, 0.5]", "goal = [8.0, 0.5]\nspeed = 2"), r"agents\[0\] \(the 1st \[\[agents\]\]\): unknown key 'speed' \(valid keys: start, goal, dynamics, radius\)"),
    (("max_time = 60.0", "max_tme = 60.0"), r"s.toml: unknown key 'max_tme' \(valid keys: name, agents, max_time, defaults, obstacles\)"),
    (("radius = 0.3", 'radius = "big"'), r"agents\[0\]\.radius .*: expected a number, got `str`"),
    (("radius = 0.3", "radius = -0.3"), r"agents\[0\]\.radius .*: must be a positive number of metres, got -0.3"),
    (("goal = [8.0, 0.5]", "goal = [8.0, 0.5, 1.0]"), r"agents\[0\]\.goal .*: expected `array` of length 2"),
    (("start = [-8.0, 0.5, 0.0]", "start = [-8.0, 0.5]"), r"agents\[0\]\.start .*: expected \[x, y, heading\]"),
    (('dynamics = "unicycle"', 'dynamics = "tank"'), r"agents\[0\]\.dynamics .*: unknown robot model 'tank'"),
    (('name = "pillars"', 'name = "my map"'), r"name: 'my map' must be letters"),
    (("max_time = 60.0", "max_time = -1"), r"max_time: must be a positive number of seconds"),
    (("max_time = 60.0", "max_time = = 60"), r"not valid TOML: .*line 2"),
    (("[[agents]]\nstart = [8.0", "[[agents]]\ngoal = [1, 1]\nstart = [8.0"), r"not valid TOML: Cannot overwrite a value \(at line 20"),
    (('name = "pillars"\n', ""), r"missing required key 'name'"),
])
def test_bad_input_names_the_file_the_entry_and_the_problem(tmp_path, change, message):
    old, new = change
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(UsageError, match=message) as err:
        read_scenario_file(path)
    assert str(err.value).startswith(f"{path}: ") and err.value.exit_status == 2
    assert "\n" not in str(err.value)


def test_a_goal_no_route_reaches(tmp_path):
    room = "".join(f"\n[[obstacles]]\nvertices = {v}\n" for v in (
        "[[-1, -1], [1, -1], [1, -0.8], [-1, -0.8]]", "[[-1, 0.8], [1, 0.8], [1, 1], [-1, 1]]",
        "[[-1, -0.8], [-0.8, -0.8], [-0.8, 0.8], [-1, 0.8]]", "[[0.8, -0.8], [1, -0.8], [1, 0.8], [0.8, 0.8]]"))
    text = f'name = "room"\n{room}\n[[agents]]\nstart = [-3, 0, 0]\ngoal = [0, 0]\n'
    with pytest.raises(UsageError, match=r"agents\[0\]\.goal .*: no route from \(-3, 0\) to \(0, 0\)"):
        read_scenario_file(write(tmp_path, text))


def test_a_missing_file_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="nope.toml: cannot read the scenario file"):
        read_scenario_file(tmp_path / "nope.toml")


# -- on the command line -----------------------------------------------------------------------

PILLAR = """\
name = "pillar"
max_time = 20.0

[[obstacles]]
vertices = [[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]]

[[agents]]
start = [-3.0, 0.0, 0.0]
goal = [3.0, 0.0]

[[agents]]
start = [3.0, 0.3, 3.14159]
goal = [-3.0, 0.3]
"""


def test_eval_runs_a_scenario_file_and_the_log_and_plot_hold_the_map(tmp_path):
    import json

    from cli_support import run_swarm
    from swarm.runlog import LOG_FILE, read_run_log

    path = write(tmp_path, PILLAR, "pillar.toml")
    out = tmp_path / "run"
    result = run_swarm("eval", "--scenario", path, "--method", "orca", "--out", out, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "pillar" and summary["arrived"] == 2
    assert summary["obstacle_collisions"] == 0 and summary["min_obstacle_clearance"] > 0.25
    log = read_run_log(out / LOG_FILE)
    np.testing.assert_array_equal(log.obstacles[0], [[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]])
    setup = json.loads((out / "setup.json").read_text())
    assert setup["scenario"]["obstacles"] == [[[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]]]
    plotted = run_swarm("plot", out, "-o", tmp_path / "p.png", cwd=tmp_path)
    assert plotted.returncode == 0, plotted.stderr
    assert (tmp_path / "p.png").stat().st_size > 20_000
    # The same run again from its setup.json.
    again = run_swarm("eval", "--setup", out / "setup.json", "--out", tmp_path / "again", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["final_states"] == summary["final_states"]


ROOM = """
[[obstacles]]
vertices = [[-1.0, 5.0], [1.0, 5.0], [1.0, 5.2], [-1.0, 5.2]]

[[obstacles]]
vertices = [[-1.0, 6.8], [1.0, 6.8], [1.0, 7.0], [-1.0, 7.0]]

[[obstacles]]
vertices = [[-1.0, 5.2], [-0.8, 5.2], [-0.8, 6.8], [-1.0, 6.8]]

[[obstacles]]
vertices = [[0.8, 5.2], [1.0, 5.2], [1.0, 6.8], [0.8, 6.8]]

[[agents]]
start = [-3.0, 3.0, 0.0]
goal = [0.0, 6.0]
"""  # a closed room with a goal inside it, none of its walls in the way of the pillar's agents


@pytest.mark.parametrize("text, flags, message", [
    (PILLAR.replace("[0.5, 2.0], [-0.5, 2.0]", "[-0.5, 2.0], [0.5, 2.0]"), (),
     "obstacles[0].vertices (the 1st [[obstacles]]): the polygon intersects itself"),
    (PILLAR.replace("goal = [3.0, 0.0]", "goal = [0.0, 1.5]"), (), "agents[0].goal (the 1st [[agents]]): (0, 1.5) is inside obstacles[0]"),
    (PILLAR, ("--agents", "4"), "--agents do not apply to a scenario file"),
    # The whole list of bad input, each through the command line.
    (PILLAR.replace("[[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]]", "[[-0.5, 1.0], [0.5, 1.0]]"), (),
     "obstacles[0].vertices (the 1st [[obstacles]]): a polygon needs at least 3 vertices, got 2"),
    (PILLAR.replace("start = [-3.0, 0.0, 0.0]", "start = [0.0, 1.5, 0.0]"), (),
     "agents[0].start (the 1st [[agents]]): (0, 1.5) is inside obstacles[0]"),
    (PILLAR.replace("start = [3.0, 0.3, 3.14159]", "start = [-3.0, 0.3, 3.14159]"), (),
     "agents[1].start (the 2nd [[agents]]): (-3, 0.3) overlaps agents[0].start by 0.2 m"),
    (PILLAR.replace("goal = [-3.0, 0.3]", "goal = [3.0, 0.2]"), (),
     "agents[1].goal (the 2nd [[agents]]): (3, 0.2) overlaps agents[0].goal by 0.3 m"),
    (PILLAR + ROOM, (), "agents[2].goal (the 3rd [[agents]]): no route from (-3, 3) to (0, 6) keeps a disc"),
    (PILLAR.replace("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nspeed = 2.0"), (),
     "agents[0] (the 1st [[agents]]): unknown key 'speed' (valid keys: start, goal, dynamics, radius)"),
    (PILLAR.replace("max_time = 20.0", "max_time = 20.0\nseed = 3"), (),
     "bad.toml: unknown key 'seed' (valid keys: name, agents, max_time, defaults, obstacles)"),
    (PILLAR.replace("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\nradius = "big"'), (),
     "agents[0].radius (the 1st [[agents]]): expected a number, got `str`"),
    (PILLAR.replace("goal = [3.0, 0.0]", "goal = 3.0"), (),
     "agents[0].goal (the 1st [[agents]]): expected `array`, got `float`"),
    (PILLAR.replace("goal = [3.0, 0.0]", 'goal = [3.0, 0.0]\ndynamics = "tank"'), (),
     "agents[0].dynamics (the 1st [[agents]]): unknown robot model 'tank'"),
    (PILLAR.replace("goal = [3.0, 0.0]", "goal = [3.0, 0.0]\nradius = 0.0"), (),
     "agents[0].radius (the 1st [[agents]]): must be a positive number of metres, got 0.0"),
])
def test_eval_refuses_a_bad_file_with_exit_2_and_no_traceback(tmp_path, text, flags, message):
    from cli_support import run_swarm

    path = write(tmp_path, text, "bad.toml")
    result = run_swarm("eval", "--scenario", path, "--method", "orca", *flags, cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


MIXED = """\
name = "mixed"
max_time = 12.0

[defaults]
dynamics = "bicycle"

[[obstacles]]
vertices = [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]

[[agents]]
start = [-3.0, 0.2, 0.0]
goal = [3.0, 0.2]

[[agents]]
start = [3.0, -0.2, 3.14159]
goal = [-3.0, -0.2]
dynamics = "unicycle"
radius = 0.3

[[agents]]
start = [0.0, -3.0, 1.5708]
goal = [0.0, 3.0]
dynamics = "double-integrator"
radius = 0.2
"""


def test_a_file_gives_each_agent_its_model_and_radius_in_eval_and_in_a_lockstep_launch(tmp_path):
    import json

    from cli_support import run_swarm

    path = write(tmp_path, MIXED, "mixed.toml")
    runs = {}
    for command, extra in (("eval", ()), ("launch", ("--clock", "lockstep"))):
        out = tmp_path / command
        result = run_swarm(command, "--scenario", path, *extra, "--headless", "--out", out, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        runs[command] = json.loads((out / "summary.json").read_text())
        setup = json.loads((out / "setup.json").read_text())
        assert [a["dynamics"] for a in setup["scenario"]["agents"]] == ["bicycle", "unicycle", "double-integrator"]
    ref, net = runs["eval"], runs["launch"]
    for summary in (ref, net):
        assert summary["dynamics"] == ["bicycle", "unicycle", "double-integrator"]
        assert summary["radii"] == [0.25, 0.3, 0.2]  # the bicycle's radius where the file gives none
    assert net["ticks"] == ref["ticks"]
    np.testing.assert_allclose(net["final_states"], ref["final_states"], rtol=0, atol=1e-9)
    assert net["obstacle_collisions"] == ref["obstacle_collisions"]
