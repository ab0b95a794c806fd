import pytest

from elsync.errors import InputError
from elsync.scenario import load_scenario, packaged_scenarios
from elsync.scenario.schema import parse_value


def test_packaged_scenarios_listed_with_descriptions():
    listed = packaged_scenarios()
    assert "paper/nominal" in listed and listed["paper/nominal"]


def test_overrides_reach_nested_fields():
    sc = load_scenario("paper/nominal", {"schemes.kinematic.gains.L2": "0.8", "t_end": "50"})
    assert sc.t_end == 50 and sc.schemes.kinematic.gains.L2 == 0.8
    assert sc.gains("kinematic")["L2"][1, 1] == 0.8


def test_a_t_end_changed_alone_moves_the_steady_window(tmp_path):
    """robot/planar-nominal measures over [8, 20] s: a run made longer keeps the window's start
    and ends it at the new t_end, a shorter one that leaves it half its length or more ends it
    there, and one too short for that takes the default rule ([20, t_end], [t_end/2, t_end] for
    20 s or less), by --set and by a file extending it alike; a window set with the t_end is the
    user's (and refused where it does not fit), and a scenario without a window keeps the
    default rule."""
    arm = "robot/planar-nominal"
    window = {t: load_scenario(arm, {"t_end": t}).window for t in (40.0, 14.0, 13.9, "8", 5.0)}
    assert window == {40.0: (8.0, 40.0), 14.0: (8.0, 14.0), 13.9: (6.95, 13.9), "8": (4.0, 8.0), 5.0: (2.5, 5.0)}
    assert load_scenario(arm).window == (8.0, 20.0)
    assert load_scenario(arm, {"t_end": 12.0, "steady_window": [9.0, 10.0]}).window == (9.0, 10.0)
    assert load_scenario("paper/nominal", {"t_end": 80.0}).window == (60.0, 80.0)  # (half of 60-100 s left)
    assert load_scenario("paper/nominal", {"t_end": 79.0}).window == (20.0, 79.0)
    (tmp_path / "long.toml").write_text(f'extends = "{arm}"\nt_end = 30.0\n')
    (tmp_path / "short.toml").write_text(f'extends = "{arm}"\nt_end = 6.0\n')
    (tmp_path / "own.toml").write_text(f'extends = "{arm}"\nt_end = 6.0\nsteady_window = [1.0, 2.0]\n')
    assert [load_scenario(tmp_path / f"{n}.toml").window for n in ("long", "short", "own")] == [
        (8.0, 30.0), (3.0, 6.0), (1.0, 2.0)]
    with pytest.raises(InputError, match="'steady_window': must satisfy"):
        load_scenario(arm, {"t_end": 5.0, "steady_window": [8.0, 20.0]})


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"leader.colour": "red"}, "scenario field 'leader.colour' is not a known field"),
        ({"schemes.kinematic.gains.L2": -1.0}, "schemes.kinematic.gains.L2 must be positive definite"),
        ({"schemes.dynamic.gains.Kp": [[1.0, 0.2, 0], [0, 1, 0], [0, 0, 1]]},
         "schemes.dynamic.gains.Kp must be symmetric"),
        ({"follower.x0": [1.0, 2.0]}, "scenario field 'follower.x0'"),
        ({"t_end": 10.005}, "not a whole number of steps"),
        ({"dt": 0.0}, "scenario field 'dt'"),
        ({"noise.std": float("nan")}, "scenario field 'noise.std'"),
    ],
)  # fmt: skip
def test_bad_scenarios_refused_in_one_sentence(overrides, message):
    with pytest.raises(InputError) as info:
        load_scenario("paper/nominal", overrides)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_unknown_scenario_and_bad_scheme():
    with pytest.raises(InputError, match="no packaged scenario named 'paper/nope'"):
        load_scenario("paper/nope")
    with pytest.raises(InputError, match="neither a packaged name nor a file"):
        load_scenario("missing.toml")
    with pytest.raises(InputError, match="scheme must be one of kinematic, dynamic, highgain, derivative"):
        load_scenario("paper/nominal").gains("hybrid")


def test_resolved_scenario_round_trips_through_toml(tmp_path):
    sc = load_scenario("paper/nominal", {"noise.enabled": True, "follower.separation": 2.0})
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    assert load_scenario(path) == sc


def test_set_values_parse_as_toml():
    assert parse_value("[1, 2.5]") == [1, 2.5]
    assert parse_value("true") is True
    assert parse_value("linear") == "linear"
    # a text field keeps its text where TOML would read another type (name=2024 was refused as
    # "Input should be a valid string"); a quoted one is still TOML's string
    sc = load_scenario("paper/nominal", {"name": "2024", "description": "true"})
    assert (sc.name, sc.description) == ("2024", "true")
    assert load_scenario("paper/nominal", {"name": '"quoted"'}).name == "quoted"
    assert load_scenario("paper/nominal", {"t_end": "5"}).t_end == 5.0  # (a number's field: TOML's number)


def test_a_packaged_scenario_read_once_stays_as_shipped(tmp_path):
    """A packaged scenario's table is parsed once a process and shared: nothing a load does to
    its copy (overrides, a file extending it, a name) reaches the next load."""
    shipped = load_scenario("paper/force")
    changed = load_scenario("paper/force", {"t_end": 5, "name": "mine", "follower.x0": [9.0, 9.0, 0.0],
                                            "disturbances.force.enabled": False})  # fmt: skip
    assert (changed.t_end, changed.name, changed.follower.x0) == (5, "mine", [9.0, 9.0, 0.0])
    (tmp_path / "s.toml").write_text('extends = "paper/force"\nt_end = 7\n[follower]\nx0 = [8.0, 8.0, 0.0]\n')
    assert load_scenario(tmp_path / "s.toml").t_end == 7
    again = load_scenario("paper/force")
    assert again == shipped and again.name == "paper/force" and again is not shipped
    assert again.follower.x0 == shipped.follower.x0 != [8.0, 8.0, 0.0]
