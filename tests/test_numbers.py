"""Numbers in text inputs are read as the CLI reads them: ASCII digits only (uavho.numbers), in
every reader — a long-format CSV map, a cells CSV, a missions CSV, a sites CSV; and the lists a
sweep takes hold each entry once."""

from __future__ import annotations

import pytest
from conftest import small_scenario_dict

from uavho import interop
from uavho.config import scenario_from_dict
from uavho.errors import ConfigError, DataError, ScenarioError
from uavho.numbers import read_float
from uavho.sites import read_sites
from uavho.sweep.missions import draw_missions, read_missions

ODD = ["٣", "-6_0", "１", "4 0", "0x10", "", "--5"]


@pytest.mark.parametrize("text", ODD)
def test_read_float_takes_ascii_numbers_only(text):
    with pytest.raises(ValueError):
        read_float(text)


@pytest.mark.parametrize("text, value", [("-65.5", -65.5), (" 1e-7 ", 1e-7), ("+3", 3.0),
                                         (".5", 0.5), ("7.", 7.0), ("-inf", float("-inf"))])
def test_read_float_takes_what_ascii_writes(text, value):
    assert read_float(text) == value


def _map_csv(tmp_path, rsrp: str, extra: str = "") -> str:
    rows = [f"{x},{y},c{c},-70" for x in (10, 30) for y in (10, 30) for c in (0, 1)]
    rows[3] = f"10,30,c1,{rsrp}{extra}"
    p = tmp_path / "map.csv"
    p.write_text("x_m,y_m,cell,rsrp_dbm\n" + "\n".join(rows) + "\n")
    return str(p)


@pytest.mark.parametrize("rsrp, extra, words", [
    ("٣", "", "line 5: rsrp_dbm = .* is not a number"),
    ("-6_0", "", "line 5: rsrp_dbm = '-6_0' is not a number"),
    ("1e400", "", "line 5: rsrp_dbm = '1e400' is not a finite number"),
    ("-70", ",9", "line 5: 5 fields, the header has 4"),
])
def test_a_map_csv_with_an_odd_number_names_its_line(tmp_path, rsrp, extra, words):
    with pytest.raises(DataError, match=words):
        interop.import_heatmap(_map_csv(tmp_path, rsrp, extra), altitude_m=40.0)


def test_a_map_csv_of_plain_numbers_is_read(tmp_path):
    hm = interop.import_heatmap(_map_csv(tmp_path, "-71.5"), altitude_m=40.0)
    assert hm.rsrp.shape == (2, 2, 2) and float(hm.rsrp[0, 1, 1]) == -71.5


@pytest.mark.parametrize("row, words", [
    ("1_00,100,2900,2900", "line 2: the four coordinates must be numbers"),
    ("١٠٠,100,2900,2900", "line 2: the four coordinates must be numbers"),
])
def test_a_missions_csv_reads_ascii_numbers_only(tmp_path, row, words):
    p = tmp_path / "m.csv"
    p.write_text(f"start_x,start_y,goal_x,goal_y\n{row}\n")
    with pytest.raises(DataError, match=words):
        read_missions(p)


def test_a_mission_given_twice_is_refused(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("start_x,start_y,goal_x,goal_y\n100,100,2900,2900\n5,5,9,9\n100,100,2900,2900\n")
    with pytest.raises(DataError, match="line 4: the same mission as line 2"):
        read_missions(p)
    # drawn missions are distinct, even where the area holds few
    drawn = draw_missions(200, 300.0, 20.0, min_separation_m=300.0)
    assert len(set(drawn)) == 200
    with pytest.raises(ConfigError, match="only .* distinct missions"):
        draw_missions(10_000, 100.0, 20.0, min_separation_m=90.0)


def test_a_sites_csv_reads_ascii_numbers_only(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("name,x_m,y_m,height_m,azimuths_deg\nA,1_00,100,25,0;120;240\n")
    with pytest.raises(ScenarioError, match="x_m must be a number"):
        read_sites(p)


def test_two_sites_of_one_name_are_refused():
    d = small_scenario_dict()
    d["sites"][1]["name"] = "A"
    with pytest.raises(ScenarioError, match="sites\\[1\\] and sites\\[0\\] are both named 'A'"):
        scenario_from_dict(d)


def test_a_short_and_a_long_row_do_not_cancel_out(tmp_path):
    """The fast reader counts each line's fields (a short row and a long one used to add up to
    the right total and pass)."""
    p = tmp_path / "m.csv"
    p.write_text("x_m,y_m,cell,rsrp_dbm\n10,10,A\n10,30,A,-60,9\n30,10,A,-61\n30,30,A,-62\n")
    with pytest.raises(DataError, match="line 2: 3 fields, the header has 4"):
        interop.import_heatmap(p, altitude_m=40.0)
