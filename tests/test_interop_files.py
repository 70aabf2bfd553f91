"""Files in and out, checked by independent readers and writers: rasterio (GeoTIFF), trimesh and plyfile (PLY),
a PCD written here from the format's specification, PyYAML (configs)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from m4jax.grid import GridSpec
from m4jax.interop import clouds, config, planfile, poses, raster

rasterio = pytest.importorskip("rasterio")


def from_origin(west, north, xsize, ysize):
    """A north-up affine transform (rasterio's ``from_origin``, built with ``@``)."""
    from affine import Affine

    return Affine.translation(west, north) @ Affine.scale(xsize, -ysize)


def test_geotiff_written_by_rasterio_reads_with_its_georeference(tmp_path):
    z = np.arange(12, dtype=np.float32).reshape(3, 4)  # raster row 0 = north
    z[0, 0] = -9999.0
    path = tmp_path / "dem.tif"
    with rasterio.open(path, "w", driver="GTiff", height=3, width=4, count=1, dtype="float32", crs="EPSG:32632",
                       transform=from_origin(500000.0, 4100030.0, 10.0, 10.0), nodata=-9999.0) as ds:
        ds.write(z, 1)
    dem = raster.read_dem(path)
    assert dem.grid == GridSpec(10.0, (3, 4), (500000.0, 4100000.0))
    assert "32632" in dem.crs or "UTM zone 32N" in dem.crs
    np.testing.assert_array_equal(dem.valid, np.flipud(z != -9999.0))
    np.testing.assert_array_equal(dem.height[dem.valid], np.flipud(z)[dem.valid])
    # the world point of each raster pixel centre, by rasterio, lands in the cell holding its value
    with rasterio.open(path) as ds:
        for r in range(3):
            for c in range(4):
                x, y = ds.xy(r, c)
                rc = dem.grid.world_to_cell([x, y])
                if z[r, c] != -9999.0:
                    assert dem.height[rc[0], rc[1]] == z[r, c]
    out = raster.write_dem(tmp_path / "out.tif", dem.height, dem.grid, "EPSG:32632", valid=dem.valid)
    with rasterio.open(out) as ds:
        assert ds.crs.to_epsg() == 32632 and tuple(ds.transform)[:6] == (10.0, 0.0, 500000.0, 0.0, -10.0, 4100030.0)
        back = ds.read(1, masked=True)
        np.testing.assert_array_equal(back.mask, z == -9999.0)
        np.testing.assert_array_equal(back.filled(-9999.0), z)


def test_bad_rasters_are_named(tmp_path):
    z = np.zeros((3, 3), np.float32)
    for name, crs in (("nocrs.tif", None), ("deg.tif", "EPSG:4326")):
        with rasterio.open(tmp_path / name, "w", driver="GTiff", height=3, width=3, count=1, dtype="float32", crs=crs,
                           transform=from_origin(0, 3, 1, 1)) as ds:
            ds.write(z, 1)
    with pytest.raises(ValueError, match="no CRS"):
        raster.read_dem(tmp_path / "nocrs.tif")
    with pytest.raises(ValueError, match="geographic"):
        raster.read_dem(tmp_path / "deg.tif")
    (tmp_path / "junk.tif").write_bytes(b"not a tiff")
    with pytest.raises(ValueError, match="not a readable raster"):
        raster.read_dem(tmp_path / "junk.tif")


def test_plan_from_a_geotiff_saves_a_plan_file(tmp_path, capsys):
    from m4jax.planning.cli import main

    path = tmp_path / "flat.tif"
    with rasterio.open(path, "w", driver="GTiff", height=30, width=30, count=1, dtype="float32", crs="EPSG:32632",
                       transform=from_origin(1000.0, 2003.0, 0.1, 0.1)) as ds:  # 30 x 30 at 0.1 m: a shape other tests compile
        ds.write(np.zeros((30, 30), np.float32), 1)
    rc = main(["--heightmap", str(path), "--start", "1000.6,2001.5", "--goal", "1002.4,2001.5", "--modes", "drive",
               "--save", str(tmp_path / "p.npz"), "--json"])
    out = json.loads(capsys.readouterr().out)
    f = planfile.read(tmp_path / "p.npz")
    assert rc == 0 and np.allclose(f.grid.origin, (1000.0, 2000.0))
    np.testing.assert_array_equal(np.asarray(out["path"]["waypoints"]), f.waypoints)


def test_ply_from_trimesh_and_plyfile(tmp_path):
    import trimesh
    from plyfile import PlyData, PlyElement

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3))
    trimesh.PointCloud(pts).export(tmp_path / "a.ply")  # binary little-endian float64 by trimesh
    c = clouds.read_cloud(tmp_path / "a.ply")
    np.testing.assert_allclose(c.points, pts.astype(np.float32))
    assert c.pose == clouds.IDENTITY_POSE
    v = np.array([(0.0, 1.0, 2.0), (np.nan, 0.0, 0.0), (3.0, 4.0, 5.0)], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(v, "vertex")], text=True).write(str(tmp_path / "nan.ply"))
    with pytest.raises(ValueError, match=r"1 of 3 point\(s\) have a NaN or inf coordinate \(first: point 1\)"):
        clouds.read_cloud(tmp_path / "nan.ply")
    c = clouds.read_cloud(tmp_path / "nan.ply", drop_nonfinite=True)
    np.testing.assert_array_equal(c.points, [[0, 1, 2], [3, 4, 5]]) and c.dropped == 1
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(ValueError, match="not a readable PLY"):
        clouds.read_cloud(tmp_path / "bad.ply")


def _pcd_header(n, data, viewpoint="1 2 3 0.7071068 0 0 0.7071068"):
    return (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\n"
            f"TYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT {viewpoint}\nPOINTS {n}\nDATA {data}\n")


def test_pcd_ascii_and_binary_from_the_format_spec(tmp_path):
    pytest.importorskip("pypcd4")
    pts = np.array([[0.5, -1.0, 2.0, 7.0], [1.5, 0.25, -3.0, 8.0]], np.float32)
    body = "".join(" ".join(f"{v:g}" for v in row) + "\n" for row in pts)
    (tmp_path / "a.pcd").write_text(_pcd_header(2, "ascii") + body)
    (tmp_path / "b.pcd").write_bytes(_pcd_header(2, "binary").encode() + pts.astype("<f4").tobytes())
    for name in ("a.pcd", "b.pcd"):
        c = clouds.read_cloud(tmp_path / name)
        np.testing.assert_array_equal(c.points, pts[:, :3])
        np.testing.assert_allclose(c.pose, (0.7071068, 0, 0, 0.7071068, 1, 2, 3))  # VIEWPOINT tx ty tz qw qx qy qz
    (tmp_path / "n.pcd").write_text(_pcd_header(2, "ascii") + "nan 0 0 1\n1 2 3 4\n")
    with pytest.raises(ValueError, match="NaN or inf"):
        clouds.read_cloud(tmp_path / "n.pcd")
    (tmp_path / "x.pcd").write_text("VERSION 0.7\nFIELDS a\n")
    with pytest.raises(ValueError, match="not a readable PCD"):
        clouds.read_cloud(tmp_path / "x.pcd")


def test_map_cli_maps_a_ply_cloud(tmp_path, capsys):
    import trimesh

    from m4jax.mapping.cli import main

    xs, ys = np.meshgrid(np.linspace(-1, 1, 30), np.linspace(-1, 1, 30))
    pts = np.stack([xs.ravel(), ys.ravel(), 0.3 + 0.1 * xs.ravel()], axis=1)  # a tilted plane below nothing
    trimesh.PointCloud(pts).export(tmp_path / "plane.ply")
    rc = main(["--cloud", str(tmp_path / "plane.ply"), "--resolution", "0.1", "--out", str(tmp_path / "m"),
               "--json", "--params", "min_valid_distance", "0.0", "max_height_range", "5.0"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["cloud"]["points"] == 900
    with np.load(tmp_path / "m.npz") as z:
        e, res, origin = z["elevation_world"], float(z["resolution"]), z["origin"]
    g = GridSpec(res, e.shape, tuple(origin))
    cx, _ = g.cell_centers()
    ok = np.isfinite(e)
    assert ok.sum() > 300
    np.testing.assert_allclose(e[ok], 0.3 + 0.1 * cx[ok], atol=0.02)


def test_plan_file_round_trip_keeps_extra_per_waypoint_arrays(tmp_path):
    g = GridSpec(0.5, (4, 5), (1.0, -2.0))
    w = np.array([[1.25, -1.75, 0.0], [2.25, -1.75, 0.0], [2.25, -1.75, 1.0]])
    planfile.write(tmp_path / "p.npz", height=np.zeros((4, 5)), grid=g, start=(1.25, -1.75), goal=(2.25, -1.75),
                   waypoints=w, modes=["drive", "drive", "fly"], frame_id="odom", times_s=[0, 1, 3],
                   per_waypoint={"headings_rad": [0.0, 0.0, 0.5]}, extras={"value": np.ones((2, 4, 5))})
    with np.load(tmp_path / "p.npz", allow_pickle=False) as z:  # numpy alone reads the layout
        assert str(z["frame_id"]) == "odom" and float(z["resolution"]) == 0.5 and z["segment"].tolist() == [0, 0, 1]
    f = planfile.read(tmp_path / "p.npz")
    np.testing.assert_array_equal(f.waypoints, w)
    assert f.modes == ("drive", "drive", "fly") and f.grid == g and f.frame_id == "odom"
    np.testing.assert_array_equal(f.per_waypoint["wp_headings_rad"], [0, 0, 0.5])
    assert set(f.extras) == {"value"}
    np.savez(tmp_path / "bad.npz", waypoints=w, modes=np.array(["a", "b", "c"]), resolution=0.5, height=np.zeros((4, 5)),
             times_s=np.array([0.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="times_s must be non-decreasing"):
        planfile.read(tmp_path / "bad.npz")


EM_CUPY = """\
elevation_mapping:
  ros__parameters:
    resolution: 0.05
    map_length: 6.0
    sensor_noise_factor: 0.03
    mahalanobis_thresh: 2.5
    max_drift: 0.2
    map_frame: 'odom'
    update_pose_fps: 10.0
    enable_drift_compensation: false
"""


def test_em_cupy_parameters_yaml_becomes_map_options(tmp_path, capsys):
    import yaml

    from m4jax.mapping.cli import main

    (tmp_path / "p.yaml").write_text(EM_CUPY)
    rc = main(["--config", str(tmp_path / "p.yaml"), "--noise-power", "3", "--dump-config"])
    cap = capsys.readouterr()
    d = yaml.safe_load(cap.out)
    assert rc == 0 and d["resolution"] == 0.05 and d["window"] == 6.0 and d["frame_id"] == "odom"
    assert d["params"]["noise_factor"] == 0.03 and d["params"]["mahalanobis_thresh"] == 2.5
    assert d["params"]["max_drift"] == 0.2 and d["params"]["enable_drift_compensation"] is False
    assert d["noise_power"] == 3 and d["params"]["noise_power"] == 3.0  # the flag beats the file
    assert "update_pose_fps" in cap.err
    (tmp_path / "bad.yaml").write_text("resolutoin: 0.05\n")
    assert main(["--config", str(tmp_path / "bad.yaml"), "--dump-config"]) == 65
    assert "unknown key 'resolutoin'" in capsys.readouterr().err


def test_plan_config_round_trips_through_dump(tmp_path, capsys):
    import yaml

    from m4jax.planning.cli import main

    (tmp_path / "c.yaml").write_text("modes: drive\nenergy:\n  name: thesis\n  fly_power_W: 80\n")
    assert main(["--config", str(tmp_path / "c.yaml"), "--dump-config"]) == 0
    d = yaml.safe_load(capsys.readouterr().out)
    assert d["modes"] == "drive" and d["energy"]["name"] == "thesis" and d["energy"]["fly_power_W"] == 80.0
    (tmp_path / "d.yaml").write_text(yaml.safe_dump(d))
    assert main(["--config", str(tmp_path / "d.yaml"), "--dump-config"]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == d


def test_pose_orders_against_jaxlie():
    import jaxlie

    T = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.from_rpy_radians(0.1, -0.2, 0.3), np.array([1.0, 2, 3]))
    wxyz_xyz = np.asarray(T.wxyz_xyz, np.float64)
    q, t = wxyz_xyz[:4], wxyz_xyz[4:]
    ros = np.array([*t, q[1], q[2], q[3], q[0]])
    np.testing.assert_allclose(poses.to_wxyz_xyz(ros, "ros"), wxyz_xyz, atol=1e-7)
    np.testing.assert_allclose(poses.from_wxyz_xyz(wxyz_xyz, "ros"), ros)
    np.testing.assert_allclose(poses.to_wxyz_xyz(np.array([*t, *q]), "xyz_wxyz"), wxyz_xyz, atol=1e-7)
    with pytest.raises(ValueError, match="zero quaternion"):
        poses.to_wxyz_xyz(np.zeros(7), "ros")
    with pytest.raises(ValueError, match="unknown pose order"):
        poses.to_wxyz_xyz(ros, "xyzw")


def test_config_module_rejects_non_mappings(tmp_path):
    (tmp_path / "l.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="YAML mapping"):
        config.load_yaml(tmp_path / "l.yaml")
