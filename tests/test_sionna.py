"""Ray-traced maps (Sionna RT, docs/raytracing.md): the backend checks, the cache key, and real
solves of a one-building scene written here, with few rays.

Without the ``sionna`` extra (or a libLLVM >= 17) the solving tests skip with the reason; CI sets
``UAVHO_REQUIRE_SIONNA=1`` (``.ci/run``), under which they fail instead of skipping.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
from conftest import write_scenario_toml

from uavho import raytrace, store
from uavho import sites as site_files
from uavho.config import (
    RayTracingConfig,
    default_scene_sites,
    load_scenario,
    scenario_from_dict,
    scene_scenario,
    with_raytracing,
)
from uavho.errors import BackendError, ConfigError, ScenarioError
from uavho.radio.builder import heatmap_identity, tensor_config
from uavho.report import FIGURES
from uavho.report.coverage import coverage_figure
from uavho.report.loading import load_heatmaps
from uavho.sweep import SweepDir, load_sweep


def _needs_sionna():
    """Skip (locally) or fail (CI) unless Sionna RT can run here."""
    try:
        raytrace.configure_backend()
    except BackendError as exc:
        if os.environ.get("UAVHO_REQUIRE_SIONNA"):
            pytest.fail(f"UAVHO_REQUIRE_SIONNA is set but Sionna RT cannot run: {exc}")
        pytest.skip(f"Sionna RT cannot run here: {exc}")


#: One 20 x 20 x 30 m concrete block centred at the origin.
BOX_XML = """<scene version="2.1.0">
  <bsdf type="itu-radio-material" id="mat-itu_concrete">
    <string name="type" value="concrete"/>
    <float name="thickness" value="0.2"/>
  </bsdf>
  <shape type="cube" id="block">
    <transform name="to_world">
      <scale x="10" y="10" z="15"/>
      <translate x="0" y="0" z="15"/>
    </transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
</scene>
"""

FAST = {"samples_per_tx": 20_000, "max_depth": 1, "seed": 3}


@pytest.fixture
def box_xml(tmp_path):
    path = tmp_path / "box.xml"
    path.write_text(BOX_XML)
    return path


def box_dict(xml, **rt) -> dict:
    """A 200 x 200 m grid of 10 m cells centred on the block, one three-sector site."""
    return {"scenario": {"name": "box", "area_m": 200.0, "step_m": 10.0},
            "radio": {"fc_hz": 1.8e9, "tx_power_dbm": 27.0,
                      "antenna": {"n_elements": 4, "tilt_deg": 5.0}},
            "city": {"source": "sionna", "scene": str(xml), "origin_m": [-100.0, -100.0],
                     "raytracing": {**FAST, **rt}},
            "sites": [{"name": "A", "x_m": 30.0, "y_m": 100.0, "height_m": 20.0,
                       "azimuths_deg": [0.0, 120.0, 240.0]}]}


# --------------------------------------------------------------------------- without Sionna


def test_missing_extra_is_one_line(monkeypatch):
    monkeypatch.setattr(raytrace, "sionna_version", lambda: None)
    with pytest.raises(BackendError, match=r"pip install 'uavho\[sionna\]'"):
        raytrace.configure_backend({})


def test_llvm_too_old_or_missing_says_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setattr(raytrace, "sionna_version", lambda: "2.2.0")
    (tmp_path / "libLLVM-15.so.1").write_bytes(b"")
    with pytest.raises(BackendError, match="only LLVM 15 was found.*apt-get install libllvm19"):
        raytrace.configure_backend({}, dirs=[tmp_path], has_cuda=False)
    with pytest.raises(BackendError, match="no libLLVM was found"):
        raytrace.configure_backend({}, dirs=[tmp_path / "none"], has_cuda=False)
    with pytest.raises(BackendError, match="names LLVM 15"):
        raytrace.configure_backend({"DRJIT_LIBLLVM_PATH": str(tmp_path / "libLLVM-15.so.1")},
                                   dirs=[], has_cuda=False)
    new = tmp_path / "libLLVM.so.19.1"
    new.write_bytes(b"")
    env = {}
    raytrace.configure_backend(env, dirs=[tmp_path], has_cuda=False)
    assert env["DRJIT_LIBLLVM_PATH"] == str(new)  # set when unset and a recent one is there


def test_model_city_keys_are_unchanged():
    """The ray-tracing fields stay out of a model city's key (caches and sweeps stay valid)."""
    d = tensor_config(load_scenario("leuven"), 40.0, "geometric")
    assert not set(d["city"]) & {"source", "scene", "origin_m", "raytracing"}
    assert "sionna" not in d


def test_every_raytracing_setting_changes_the_key(box_xml):
    sc = scenario_from_dict(box_dict(box_xml))
    keys = {heatmap_identity(sc, 40.0, "geometric")[1]}
    for k, v in {"samples_per_tx": 30_000, "max_depth": 2, "reflection": False,
                 "diffraction": True, "scattering": True, "refraction": False,
                 "seed": 4}.items():
        keys.add(heatmap_identity(with_raytracing(sc, **{k: v}) if k != "seed" else
                                  dataclasses.replace(sc, city=dataclasses.replace(
                                      sc.city, raytracing=dataclasses.replace(
                                          sc.city.raytracing, seed=v))), 40.0, "geometric")[1])
    box_xml.write_text(BOX_XML.replace('x="10"', 'x="11"'))  # the scene's content
    keys.add(heatmap_identity(sc, 40.0, "geometric")[1])
    assert len(keys) == 9
    cfg = tensor_config(sc, 40.0, "geometric")
    assert cfg["sionna"]["version"] == raytrace.sionna_version()


def test_scenario_checks(box_xml):
    bad = box_dict(box_xml)
    bad["city"]["raytracing"]["samples_per_tx"] = 10
    with pytest.raises(ScenarioError, match="samples_per_tx"):
        scenario_from_dict(bad)
    with pytest.raises(ScenarioError, match="needs city.scene"):
        scenario_from_dict({**box_dict(box_xml), "city": {"source": "sionna"}})
    with pytest.raises(ScenarioError, match="need city.source"):
        scenario_from_dict({**box_dict(box_xml), "city": {"scene": "munich"}})
    with pytest.raises(ScenarioError, match="does not exist"):
        scenario_from_dict({**box_dict(box_xml), "city": {"source": "sionna",
                                                          "scene": "nope.xml"}})
    with pytest.raises(ConfigError, match="--samples"):
        with_raytracing(scenario_from_dict(box_dict(box_xml)), samples_per_tx=5)
    assert RayTracingConfig().samples_per_tx == 300_000


def test_cli_one_line_errors(cli, tmp_path, monkeypatch):
    code, _, err = cli("build-heatmap", "--source", "sionna")
    assert code == 1 and "needs --scene" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("build-heatmap", "--source", "model", "--scene", "munich")
    assert code == 1 and "--scene is a ray-traced scene, not --source model" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = cli("build-heatmap", "--samples", "10000")
    assert code == 1 and "--samples needs a ray-traced city" in err
    # sweep takes the same options, with the same one line on a model city, before any work
    monkeypatch.chdir(tmp_path)
    for args, option in [(("--samples", "10000"), "--samples"),
                         (("--source", "model", "--no-refraction"), "--refraction")]:
        code, _, err = cli("sweep", *args, "--jobs", "1")
        assert code == 1 and f"{option} needs a ray-traced city" in err, err
        assert len(err.strip().splitlines()) == 1
    code, _, err = cli("sweep", "--source", "sionna", "--scene", "munich", "--max-depth", "11")
    assert code == 1 and "--max-depth = 11 is out of range" in err
    assert not (tmp_path / "results").exists()  # no sweep folder was made
    monkeypatch.setattr(raytrace, "sionna_version", lambda: None)
    code, _, err = cli("build-heatmap", "--source", "sionna", "--scene", "munich")
    assert code == 1 and "pip install 'uavho[sionna]'" in err
    assert len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- with Sionna


def test_a_layout_option_out_of_range_is_named_as_the_option(cli, box_xml):
    _needs_sionna()
    code, _, err = cli("build-heatmap", "--source", "sionna", "--scene", box_xml, "--isd", "1")
    assert code == 1 and "uavho: error: --isd = 1.0 is out of range: allowed is [" in err, err
    assert "layout." not in err and len(err.strip().splitlines()) == 1


def test_not_a_mitsuba_scene_is_one_line(cli, tmp_path):
    _needs_sionna()
    bad = tmp_path / "bad.xml"
    bad.write_text("<scene version='2.1.0'><shape type='obj'>")
    code, _, err = cli("build-heatmap", "--source", "sionna", "--scene", str(bad))
    assert code == 1 and "is not a valid Mitsuba scene" in err
    assert len(err.strip().splitlines()) == 1


def test_free_space_gain_at_a_clear_point(box_xml):
    """One TR 38.901 element aimed at a point 50 m away and 50 m below, nothing in between:
    the path gain of that cell is G_max (8 dBi) - FSPL within 1 dB."""
    _needs_sionna()
    tilt = 45.0
    tx = raytrace.Tx(x=-50.0, y=60.0, z=90.0, azimuth_deg=0.0, tilt_deg=tilt, power_dbm=0.0)
    pg = raytrace.path_gain(str(box_xml), [tx], fc_hz=1.8e9, n_elements=1, spacing_wl=0.5,
                            center=(0.0, 60.0, 40.0), size_m=100.0, step_m=10.0,
                            samples_per_tx=200_000, max_depth=0, reflection=False,
                            diffraction=False, scattering=False, refraction=False, seed=1)
    # cell (i, j) has its centre at x = -45 + 10 i, y = 15 + 10 j
    i, j = 5, 5  # centre (5, 65): 55 m ahead, 5 m aside, 50 m below
    d = math.dist((-50.0, 60.0, 90.0), (5.0, 65.0, 40.0))
    lam = 299_792_458.0 / 1.8e9
    fspl = 20 * math.log10(4 * math.pi * d / lam)
    got = 10 * math.log10(pg[0, i, j])
    assert abs(got - (8.0 - fspl)) < 1.0, (got, 8.0 - fspl)


def test_behind_the_building_there_is_no_los(box_xml):
    _needs_sionna()
    vis = raytrace.line_of_sight(str(box_xml), np.array([-50.0, 0.0, 10.0]),
                                 np.array([[50.0, 0.0, 10.0], [0.0, 50.0, 10.0],
                                           [50.0, 0.0, 100.0]]))
    assert vis.tolist() == [False, True, True]  # behind / beside / above the block


def test_built_map_is_a_valid_reproducible_cached_file(box_xml, cache):
    _needs_sionna()
    sc = scenario_from_dict(box_dict(box_xml))
    hm, built = store.load_or_build(sc, 40.0, cache_dir=cache)
    assert built and hm.rsrp.shape == (20, 20, 3)
    again = store.read_heatmap(hm.path, expect_key=hm.key)  # the model maps' checks
    a = again.attrs
    assert a["source"] == "sionna-rt" and a["sionna_version"] == raytrace.sionna_version()
    assert a["rt_samples_per_tx"] == FAST["samples_per_tx"] and a["scene_digest"].startswith(
        "sha256:")
    assert not again.shadow_db.any()
    assert again.buildings.max() == pytest.approx(30.0, abs=0.5)  # the block, 30 m tall
    assert again.buildings[10, 10] > 29 and again.buildings[0, 0] == 0
    # the block hides the points behind it from the antenna (west of it, 40 m > 30 m roof)
    assert again.los.mean() > 0.5 and not again.los.all()
    assert np.isfinite(again.rsrp).mean() > 0.5
    # the mast is at 20 m above ground
    assert np.allclose(again.cells["height_m"], 20.0)
    rebuilt, _ = store.load_or_build(sc, 40.0, cache_dir=cache, force=True)
    assert np.array_equal(rebuilt.rsrp, hm.rsrp, equal_nan=True)  # bit for bit
    assert np.array_equal(rebuilt.los, hm.los)


def test_settings_that_trace_only_direct_rays_are_said(box_xml, cache):
    """Depth 0 with interactions on, or depth > 0 with none on, trace the direct rays only: the
    build says so (the map's provenance would list settings that did nothing)."""
    rt = RayTracingConfig
    assert store.idle_raytracing(rt()) is None
    assert "diffraction" in store.idle_raytracing(rt(max_depth=0, diffraction=True))
    assert "--max-depth 2 changes nothing" in store.idle_raytracing(
        rt(reflection=False, refraction=False))
    assert store.idle_raytracing(rt(max_depth=0, reflection=False, refraction=False)) is None
    _needs_sionna()
    said = []
    sc = scenario_from_dict(box_dict(box_xml, max_depth=0))
    store.load_or_build(sc, 40.0, cache_dir=cache, on_warning=said.append)
    assert len(said) == 1 and "--max-depth 0 traces the direct rays only" in said[0]


def test_plan_and_train_run_on_the_ray_traced_map(cli, cache, box_xml, tmp_path):
    _needs_sionna()
    d = box_dict(box_xml)
    d["scenario"].update({"warehouse_m": [20.0, 20.0], "dropoff_m": [180.0, 170.0]})
    toml = write_scenario_toml(tmp_path / "box.toml", d)
    code, out, err = cli("build-heatmap", "--scenario", toml, "--h", "40")
    assert code == 0 and "built" in out, err
    code, out, err = cli("plan", "--scenario", toml, "--h", "40", "--algorithm", "optimal")
    assert code == 0, err
    code, out, err = cli("train", "--scenario", toml, "--h", "40", "--episodes", "50")
    assert code == 0, err
    assert len(list(cache.glob("*.h5"))) == 1  # both used the cached map


# --------------------------------------------------------------------------- sites, layouts, area

#: Two concrete blocks (12 and 9 m half-heights: 24 and 18 m tall) on a 140 x 125 m extent.
TOWN_XML = """<scene version="2.1.0">
  <bsdf type="itu-radio-material" id="mat-itu_concrete">
    <string name="type" value="concrete"/>
    <float name="thickness" value="0.2"/>
  </bsdf>
  <shape type="cube" id="block1">
    <transform name="to_world">
      <scale x="20" y="15" z="12"/>
      <translate x="-50" y="40" z="12"/>
    </transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
  <shape type="cube" id="block2">
    <transform name="to_world">
      <scale x="15" y="25" z="9"/>
      <translate x="55" y="-45" z="9"/>
    </transform>
    <ref id="mat-itu_concrete" name="bsdf"/>
  </shape>
</scene>
"""


@pytest.fixture
def town_xml(tmp_path):
    path = tmp_path / "town.xml"
    path.write_text(TOWN_XML)
    return path


SITES_CSV = "name,x_m,y_m,height_m,azimuths_deg,tilt_deg\nA,30,100,20,0;120;240,\nB,110,40,,90,4\n"


def test_sites_csv_is_read_and_checked(tmp_path):
    f = tmp_path / "sites.csv"
    f.write_text(SITES_CSV)
    rows = site_files.read_sites(f)
    assert [r for _, r in rows] == [
        {"name": "A", "x_m": 30.0, "y_m": 100.0, "height_m": 20.0,
         "azimuths_deg": [0.0, 120.0, 240.0]},
        {"name": "B", "x_m": 110.0, "y_m": 40.0, "azimuths_deg": [90.0], "tilt_deg": 4.0}]
    secret = "s3cr3t-line-of-the-file"
    for body, match in [
            ("x_m,y_m\n1,2\n", "lacks the column"),
            ("x_m,y_m,azimuths_deg,colour\n1,2,0,red\n", "distinct columns among"),
            (f"x_m,y_m,azimuths_deg\n1,{secret},0\n", "line 2: y_m must be a number"),
            ("x_m,y_m,azimuths_deg\n1,2,0,9\n", "line 2 has 4 fields"),
            ("x_m,y_m,azimuths_deg\n1,nan,0\n", "must be finite"),
            ("x_m,y_m,azimuths_deg\n", "has no sites")]:
        f.write_text(body)
        with pytest.raises(ScenarioError, match=match) as exc:
            site_files.read_sites(f)
        assert secret not in str(exc.value) and "\n" not in str(exc.value)
    (tmp_path / "dir.csv").mkdir()
    with pytest.raises(ScenarioError, match="is a folder"):
        site_files.read_sites(tmp_path / "dir.csv")
    with pytest.raises(ScenarioError, match="give a .toml file"):
        site_files.read_sites(tmp_path / "sites.txt")
    big = tmp_path / "big.csv"
    big.write_bytes(b"x" * (site_files.MAX_SITES_BYTES + 1))
    with pytest.raises(ScenarioError, match="at most"):
        site_files.read_sites(big)


def test_lattices_and_rooftops():
    hexa = site_files.lattice_sites(1000.0, 200.0, "hex")
    square = site_files.lattice_sites(1000.0, 200.0, "square")
    assert len(square) == 25 and {s["x_m"] for s in square} == {50.0, 250.0, 450.0, 650.0,
                                                                 850.0}
    assert len(hexa) == 30 and hexa[5]["x_m"] == 150.0  # the second row is shifted by isd / 2
    # the default network of a scene is the 400 m hexagonal lattice, as before
    assert default_scene_sites(1480.0) == site_files.lattice_sites(1480.0, 400.0, "hex")
    buildings = np.zeros((10, 10))
    buildings[7, 2] = 30.0  # one roof at (75, 25) m (10 m cells)
    moved = site_files.onto_rooftops([{"x_m": 60.0, "y_m": 30.0, "height_m": 25.0},
                                      {"x_m": 10.0, "y_m": 90.0, "height_m": 25.0}],
                                     buildings, 10.0, radius_m=20.0)
    assert moved[0] == {"x_m": 75.0, "y_m": 25.0, "height_m": 33.0}  # roof + 3 m
    assert moved[1] == {"x_m": 10.0, "y_m": 90.0, "height_m": 25.0}  # no roof near: stays


def test_layout_needs_a_scene_and_excludes_sites(box_xml):
    d = box_dict(box_xml)
    with pytest.raises(ScenarioError, match="both give the sites"):
        scenario_from_dict({**d, "layout": {"isd_m": 50.0}})
    with pytest.raises(ScenarioError, match="needs city.source = 'sionna'"):
        scenario_from_dict({"scenario": {"name": "m"}, "layout": {"isd_m": 500.0},
                            "sites": d["sites"]})
    no_sites = {k: v for k, v in d.items() if k != "sites"}
    with pytest.raises(ScenarioError, match="layout.lattice"):
        scenario_from_dict({**no_sites, "layout": {"lattice": "triangle"}})
    with pytest.raises(ScenarioError, match="layout.isd_m"):
        scenario_from_dict({**no_sites, "layout": {"isd_m": 5.0}})
    sq = scenario_from_dict({**no_sites, "layout": {"isd_m": 100.0, "lattice": "square"}})
    assert [(s.x_m, s.y_m) for s in sq.sites] == [(25.0, 25.0), (125.0, 25.0), (25.0, 125.0),
                                                   (125.0, 125.0)]


def test_rooftop_layout_and_area_on_a_scene(town_xml):
    _needs_sionna()
    sc = scene_scenario(str(town_xml), rooftops=True, isd_m=60.0)
    hm_b, _ = raytrace.grid_buildings(sc.city.scene, sc.city.origin_m, sc.grid_size, sc.step_m)
    on_roofs = [s for s in sc.sites if s.height_m != 25.0]
    assert on_roofs  # some lattice sites found a roof within 30 m
    for s in on_roofs:
        i, j = int(s.x_m // sc.step_m), int(s.y_m // sc.step_m)
        assert hm_b[i, j] >= site_files.ROOF_MIN_M
        assert s.height_m == pytest.approx(hm_b[i, j] + 3.0, abs=0.06)
    plain = scene_scenario(str(town_xml))
    part = scene_scenario(str(town_xml), area=(-70.0, 0.0, 0.0, 55.0))
    assert part.area_m == 80.0 and part.city.origin_m == (-75.0, -12.5)  # 4 steps, centred
    keys = {heatmap_identity(s, 30.0, "geometric")[1] for s in (plain, part)}
    assert len(keys) == 2  # the area is in the key
    with pytest.raises(ConfigError, match="is not inside the scene"):
        scene_scenario(str(town_xml), area=(-100.0, 0.0, 0.0, 50.0))
    with pytest.raises(ConfigError, match="is empty"):
        scene_scenario(str(town_xml), area=(0.0, 0.0, 0.0, 50.0))


def test_the_trajectory_figure_marks_the_warehouse_of_the_sweeps_area():
    """The report places the warehouse and drop-off of a sweep over part of a scene (--area)
    from that area's scenario, not from the whole scene's (only the scene's extent is read)."""
    _needs_sionna()
    from types import SimpleNamespace

    from uavho.report.trajectories import _scenario_points
    from uavho.sweep import SweepConfig

    ox, oy = scene_scenario("munich").city.origin_m
    area = (ox + 200.0, oy + 200.0, ox + 700.0, oy + 700.0)
    part = scene_scenario("munich", area=area)
    x = (np.arange(part.grid_size) + 0.5) * part.step_m  # a built map's grid frame
    grid = SimpleNamespace(x=x, y=x, step_m=part.step_m)

    def snapped(p):
        return float(x[np.argmin(np.abs(x - p[0]))]), float(x[np.argmin(np.abs(x - p[1]))])
    points = _scenario_points(
        SimpleNamespace(config=SweepConfig(scenario="sionna:munich", scene=(("area", area),))),
        grid)
    assert points == (snapped(part.warehouse_m), snapped(part.dropoff_m)) == (
        (50.0, 50.0), (450.0, 450.0))  # the whole scene's would be (150, 150), (490, 490)


def test_the_variant_is_the_cpu_here_and_the_gpu_with_cuda(monkeypatch):
    assert raytrace.choose_variant(cuda=True) == raytrace.CUDA_VARIANT
    assert raytrace.choose_variant(cuda=False) == raytrace.LLVM_VARIANT
    with monkeypatch.context() as m:
        m.setattr(raytrace, "sionna_version", lambda: "2.2.0")
        raytrace.configure_backend({}, dirs=[], has_cuda=True)  # a GPU needs no LLVM
    _needs_sionna()
    if raytrace.cuda_driver():
        pytest.skip("a CUDA driver is installed here")
    assert raytrace.choose_variant() == raytrace.LLVM_VARIANT
    assert raytrace.active_variant() == raytrace.LLVM_VARIANT


def test_sweep_and_report_over_a_scene(cli, cache, town_xml, tmp_path):
    """uavho sweep --source sionna --scene FILE --sites FILE.csv (two missions, and the layer
    stack, so that the report draws every figure), its resume, and its report, the coverage
    figure outlining the buildings (about 15 s)."""
    _needs_sionna()
    sites = tmp_path / "sites.csv"
    sites.write_text("name,x_m,y_m,height_m,azimuths_deg\nA,30,70,20,0;120;240\n"
                     "B,110,70,15,60;180;300\n")
    out = tmp_path / "sweep"
    args = ["sweep", "--source", "sionna", "--scene", town_xml, "--sites", sites,
            "--altitudes", "30,50", "--layers", "30,50", "--missions", "2", "--min-separation",
            "60", "--seeds", "1", "--episodes", "50", "--weights", "0.025,0.9,0.075", "--jobs",
            "1", "--out", out]
    code, _, err = cli(*args)
    assert code == 0, err
    cfg = SweepDir(out).read_config()
    assert cfg.scenario == f"sionna:{town_xml.resolve()}"
    assert cfg.scene == (("sites", str(sites.resolve())),)
    figures = {p.stem for p in (out / "figures").glob("*.png")}
    assert figures == set(FIGURES) and (out / "report.md").is_file()  # every one of them
    maps = load_heatmaps(load_sweep(out))
    assert all(hm.attrs["source"] == "sionna-rt" and hm.n_cells == 6 for hm in maps.values())
    fig = coverage_figure(maps, -65.0)
    assert all(any(c.get_gid() == "buildings" for c in ax.collections)
               for ax in fig.axes[:len(maps)])
    # resuming: nothing left to run; another scene or other sites is another sweep
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report")
    assert code == 0 and "0 runs this time" in err, err
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--isd", "100")
    assert code == 1 and "holds another sweep (scene:" in err
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--source", "sionna",
                       "--scene", "munich")
    assert code == 1 and "scenario: sionna:" in err and len(err.strip().splitlines()) == 1
    assert len(list(cache.glob("*.h5"))) == 2  # the sweep's two maps, ray-traced once


def test_sweep_records_its_raytracing_settings_and_resume_checks_them(cli, cache, town_xml,
                                                                     tmp_path):
    """sweep --samples/--max-depth/--no-reflection reach the map's key and attributes and are
    recorded in sweep.json; --resume without them runs the missing runs over the same map,
    --resume with other values is another sweep (one line naming the difference); the report
    rebuilds a missing map with them (about 10 s)."""
    _needs_sionna()
    sites = tmp_path / "sites.csv"
    sites.write_text("name,x_m,y_m,height_m,azimuths_deg\nA,30,70,20,0;120;240\n")
    out = tmp_path / "sweep"
    rt = ["--samples", "20000", "--max-depth", "1", "--no-reflection"]
    code, _, err = cli("sweep", "--source", "sionna", "--scene", town_xml, "--sites", sites,
                       *rt, "--altitudes", "30", "--algorithms", "shortest,optimal", "--weights",
                       "0.025,0.9,0.075", "--jobs", "1", "--no-report", "--out", out)
    assert code == 0, err
    cfg = SweepDir(out).read_config()
    assert cfg.raytracing == (("max_depth", 1), ("reflection", False), ("samples_per_tx", 20000))
    sc = scene_scenario(str(town_xml), sites=sites)
    traced = with_raytracing(sc, samples_per_tx=20000, max_depth=1, reflection=False)
    key = heatmap_identity(traced, 30.0, "geometric")[1]
    assert key != heatmap_identity(sc, 30.0, "geometric")[1]  # the settings are in the key
    files = list(cache.glob("*.h5"))
    assert len(files) == 1
    hm = store.read_heatmap(files[0], expect_key=key)
    assert (hm.attrs["rt_samples_per_tx"], hm.attrs["rt_max_depth"]) == (20000, 1)
    assert not hm.attrs["rt_reflection"] and hm.attrs["rt_refraction"]
    sweep = load_sweep(out)
    assert {r["heatmap_key"] for r in sweep.rows} == {key}
    # a resume given other options but not these finishes the sweep with the recorded settings
    next(iter((out / "records").glob("*.json"))).unlink()
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--altitudes", "30",
                       "--jobs", "1")
    assert code == 0 and "1 runs this time" in err, err
    assert list(cache.glob("*.h5")) == files  # no other map was traced
    code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", "--samples", "20000")
    assert code == 0 and "0 runs this time" in err, err  # the recorded value agrees
    for args, diff in [(["--samples", "30000"],
                        "[['samples_per_tx', 20000]] vs [['samples_per_tx', 30000]]"),
                       (["--reflection"], "[['reflection', False]] vs [['reflection', True]]"),
                       (["--diffraction"], "[] vs [['diffraction', True]]")]:
        code, _, err = cli("sweep", "--out", out, "--resume", "--no-report", *args)
        assert code == 1 and f"holds another sweep (raytracing: {diff}: recorded vs given)" in err
        assert len(err.strip().splitlines()) == 1
    # the same command without them is another sweep too (it would trace other maps)
    code, _, err = cli("sweep", "--source", "sionna", "--scene", town_xml, "--sites", sites,
                       "--altitudes", "30", "--algorithms", "shortest,optimal", "--weights",
                       "0.025,0.9,0.075", "--jobs", "1", "--no-report", "--out", out)
    assert code == 1 and "holds another sweep (raytracing: [['max_depth', 1]" in err, err
    # the report rebuilds a missing map with the recorded settings, to the recorded key
    files[0].unlink()
    maps = load_heatmaps(load_sweep(out))
    assert maps[30.0].key == key and maps[30.0].attrs["rt_samples_per_tx"] == 20000


def test_sweep_config_raytracing_is_checked_and_round_trips():
    """The library side of the options: checked values, sorted pairs, JSON round trip, and the
    partial comparison of a resume (only the settings given); no Sionna needed."""
    from uavho.sweep import SweepConfig
    cfg = SweepConfig(scenario="sionna:munich",
                      raytracing=(("samples_per_tx", 20000), ("max_depth", 1)))
    assert cfg.raytracing == (("max_depth", 1), ("samples_per_tx", 20000))
    assert SweepConfig.from_dict(cfg.to_dict()) == cfg
    old = {k: v for k, v in cfg.to_dict().items() if k != "raytracing"}  # before the field
    assert SweepConfig.from_dict(old).raytracing == ()
    given = SweepConfig(scenario="sionna:munich", raytracing=(("samples_per_tx", 20000),))
    assert cfg.differences(given, {"raytracing"}) == []  # max_depth was not given
    assert cfg.differences(given) == ["raytracing: [['max_depth', 1], ['samples_per_tx', 20000]]"
                                      " vs [['samples_per_tx', 20000]]"]
    other = SweepConfig(scenario="sionna:munich", raytracing=(("samples_per_tx", 30000),))
    assert cfg.differences(other, {"raytracing"}) == [
        "raytracing: [['samples_per_tx', 20000]] vs [['samples_per_tx', 30000]]"]
    for bad, match in [((("samples_per_tx", 10),), "--samples = 10 is out of range"),
                       ((("max_depth", 1.5),), "--max-depth = 1.5 is not allowed"),
                       ((("reflection", 1),), "--reflection = 1 is not allowed"),
                       ((("seed", 3),), "settings among samples_per_tx"),
                       ((("max_depth", 1), ("max_depth", 2)), "lists a value twice")]:
        with pytest.raises((ConfigError, ScenarioError), match=match):
            SweepConfig(scenario="sionna:munich", raytracing=bad)
    with pytest.raises(ConfigError, match="do not go with a heatmap_file"):
        SweepConfig(scenario="sionna:munich", heatmap_file="m.h5", heatmap_key="k",
                    altitudes_m=(40.0,), raytracing=(("max_depth", 1),))
    with pytest.raises(ConfigError, match="--max-depth needs a ray-traced city"):
        SweepConfig(raytracing=(("max_depth", 1),)).load_scenario()  # leuven, a model city


def test_scene_options_are_one_line_errors(cli, tmp_path):
    code, _, err = cli("sweep", "--isd", "300")
    assert code == 1 and "--isd needs a bare scene" in err
    code, _, err = cli("build-heatmap", "--source", "sionna", "--scene", "munich", "--area",
                       "1,2,3")
    assert code == 1 and "--area is x0,y0,x1,y1" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("build-heatmap", "--source", "sionna", "--scene", "munich", "--sites",
                       tmp_path / "s.toml", "--isd", "300")
    assert code == 1 and "both give the sites" in err


def test_a_relative_scene_file_is_stored_absolute(tmp_path, monkeypatch):
    """--scenario sionna:FILE.xml names the file absolutely, so that a sweep resumed from another
    folder (or its report) finds it; a built-in scene keeps its name (no Sionna needed)."""
    from uavho.cli.options import scene_settings
    xml = tmp_path / "town.xml"
    xml.write_text("<scene version='2.1.0'></scene>\n")
    monkeypatch.chdir(tmp_path)
    assert scene_settings("sionna:town.xml")[0] == f"sionna:{xml.resolve()}"
    assert scene_settings("sionna:munich")[0] == "sionna:munich"


def test_a_scene_implies_the_ray_tracer(tmp_path, monkeypatch):
    """--scene S alone is --source sionna --scene S (no Sionna needed to read the options)."""
    from uavho.cli.options import SourceChoice as Source
    from uavho.cli.options import scene_settings
    assert scene_settings("leuven", None, "munich") == ("sionna:munich", ())
    assert scene_settings("leuven", None, "munich", isd=300.0) == \
        scene_settings("leuven", Source("sionna"), "munich", isd=300.0)
    with pytest.raises(ConfigError, match="not --source model"):
        scene_settings("leuven", Source("model"), "munich")
