"""ROS bags in and out, read back by independent readers: the ``mcap`` package (raw records and schemas) and
rosbags' own reader (CDR decoding); grid_map's index-to-position rule written out here as the reference."""

from __future__ import annotations

import dataclasses
import glob
import json

import jaxlie
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from m4jax.grid import GridSpec
from m4jax.interop import gridmap, path_msg
from m4jax.interop.bag import BagWriter
from m4jax.interop.export import write_plan_bag, write_run_bag
from m4jax.interop.ros_messages import GRID_MAP, header, msg, typestore


@dataclasses.dataclass
class Seg:
    mode: str
    waypoints: np.ndarray
    time_s: float


@dataclasses.dataclass
class FakePlan:
    segments: tuple
    events: tuple
    reachable: bool = True

    @property
    def waypoints(self):
        return np.concatenate([s.waypoints for s in self.segments])

    @property
    def modes(self):
        return tuple(s.mode for s in self.segments for _ in s.waypoints)


PLAN = FakePlan((Seg("drive", np.array([[0.5, 0.5, 0.0], [1.5, 0.5, 0.0], [1.5, 2.5, 0.2]]), 3.0),
                 Seg("fly", np.array([[1.5, 2.5, 1.2], [2.5, 2.5, 1.2]]), 1.0)),
                (("drive", "fly", 5.0, 2.0, 1.0),))
GRID = GridSpec(0.5, (6, 8), (0.0, 0.0))


def _mcap_messages(folder):
    """``[(topic, schema name, schema text, log_time_ns, cdr bytes)]`` read by the ``mcap`` package."""
    from mcap.reader import make_reader

    (f,) = glob.glob(str(folder / "*.mcap"))
    out = []
    with open(f, "rb") as fh:
        for schema, channel, m in make_reader(fh).iter_messages(log_time_order=True):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            out.append((channel.topic, schema.name, schema.data.decode(), m.log_time, m.data))
    return out


def _rosbags_messages(folder):
    from rosbags.highlevel import AnyReader

    with AnyReader([folder], default_typestore=typestore()) as r:
        return [(c.topic, r.deserialize(raw, c.msgtype)) for c, _, raw in r.messages()]


def test_plan_bag_reads_back_in_mcap_and_rosbags(tmp_path):
    cost = np.full((2, *GRID.shape), 3.0)
    cost[0, 2:4, 3:6] = np.linspace(4.0, 9.0, 6).reshape(2, 3)
    cost[0, 0, :] = np.inf
    known = np.ones(GRID.shape, bool)
    known[5, 7] = False
    out = write_plan_bag(tmp_path / "plan_bag", PLAN, np.arange(48.0).reshape(6, 8), GRID,
                         {"drive": cost[0], "fly": cost[1]}, "odom", known, t0_s=10.0)
    raw = _mcap_messages(out)
    assert {(t, s) for t, s, *_ in raw} == {
        ("/m4jax/plan", "nav_msgs/msg/Path"), ("/m4jax/plan/modes", "std_msgs/msg/String"),
        ("/m4jax/costmap/drive", "nav_msgs/msg/OccupancyGrid"), ("/m4jax/costmap/fly", "nav_msgs/msg/OccupancyGrid"),
        ("/m4jax/map", "grid_map_msgs/msg/GridMap")}
    gm_schema = next(s for t, n, s, *_ in raw if n == GRID_MAP)
    assert "grid_map_msgs/GridMapInfo info" in gm_schema and "MSG: grid_map_msgs/GridMapInfo" in gm_schema
    assert all(lt == 10 * 10**9 for *_, lt, _ in raw)
    msgs = dict(_rosbags_messages(out))
    p = msgs["/m4jax/plan"]
    w = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in p.poses])
    np.testing.assert_array_equal(w, PLAN.waypoints)
    # stamps: drive 3 s over 1 m + 2.0099 m, switch 2 s, fly 1 s over 1 m
    d1, d2 = 1.0, np.hypot(2.0, 0.2)
    want = 10.0 + np.array([0, 3 * d1 / (d1 + d2), 3, 5, 6])
    got = np.array([q.header.stamp.sec + 1e-9 * q.header.stamp.nanosec for q in p.poses])
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert p.header.frame_id == "odom" and all(q.header.frame_id == "odom" for q in p.poses)
    yaw = [Rotation.from_quat([q.pose.orientation.x, q.pose.orientation.y, q.pose.orientation.z,
                               q.pose.orientation.w]).as_euler("xyz")[2] for q in p.poses]
    np.testing.assert_allclose(yaw, [0, np.pi / 2, 0, 0, 0], atol=1e-12)
    assert json.loads(msgs["/m4jax/plan/modes"].data)["modes"] == ["drive"] * 3 + ["fly"] * 2
    occ = msgs["/m4jax/costmap/drive"]
    assert (occ.info.width, occ.info.height, occ.info.resolution) == (8, 6, 0.5)
    vals = np.asarray(occ.data).reshape(6, 8)
    lo, hi = 3.0, 9.0
    ref = np.where(np.isfinite(cost[0]), np.rint((np.where(np.isfinite(cost[0]), cost[0], 0) - lo) / (hi - lo) * 99), 100)
    ref[5, 7] = -1
    np.testing.assert_array_equal(vals, ref)
    assert (np.asarray(msgs["/m4jax/costmap/fly"].data).reshape(6, 8)[known] == 0).all()
    g = msgs["/m4jax/map"]
    assert list(g.layers) == ["elevation", "cost_drive", "cost_fly"] and g.header.frame_id == "odom"
    # grid_map's rule: data is column-major, index (i, j) centred at pose + L/2 - (i + 0.5) res per axis
    lay = g.data[0]
    rows, cols = lay.layout.dim[1].size, lay.layout.dim[0].size
    assert lay.layout.dim[0].label == "column_index" and (rows, cols) == (8, 6)
    mat = np.asarray(lay.data).reshape(cols, rows).T
    for i in range(rows):
        for j in range(cols):
            x = g.info.pose.position.x + g.info.length_x / 2 - (i + 0.5) * g.info.resolution
            y = g.info.pose.position.y + g.info.length_y / 2 - (j + 0.5) * g.info.resolution
            r, c = GRID.world_to_cell([x, y])
            expect = np.nan if not known[r, c] else r * 8 + c
            np.testing.assert_equal(mat[i, j], np.float32(expect))


def _em_cupy_gridmap(topic_bag, f, n_x=20, n_y=16, res=0.25, centre=(3.0, -1.0), start=(5, 3), t_s=2.0):
    """A bag holding one GridMap laid out as elevation_mapping_cupy publishes ``elevation_map_raw``: layers
    elevation (NaN where invalid), variance, is_valid; column-major ('column_index' first); rolled by a circular
    buffer start index. Built from grid_map's index rule, not from m4jax's writer."""
    cx, cy = centre
    lx, ly = n_x * res, n_y * res
    i, j = np.meshgrid(np.arange(n_x), np.arange(n_y), indexing="ij")
    x = cx + lx / 2 - (i + 0.5) * res
    y = cy + ly / 2 - (j + 0.5) * res
    elev = f(x, y).astype(np.float32)
    valid = np.ones_like(elev)
    valid[:3, :3] = 0  # the corner of largest x and y: never seen
    elev = np.where(valid > 0, elev, np.nan)
    layers = {"elevation": elev, "variance": np.full_like(elev, 0.01), "is_valid": valid}
    data = []
    for m in layers.values():
        stored = np.roll(m, start, axis=(0, 1))  # storage (i, j) holds unwrapped ((i - si) mod, (j - sj) mod)
        layout = msg("std_msgs/msg/MultiArrayLayout", dim=[
            msg("std_msgs/msg/MultiArrayDimension", label="column_index", size=n_y, stride=n_x * n_y),
            msg("std_msgs/msg/MultiArrayDimension", label="row_index", size=n_x, stride=n_x)], data_offset=0)
        data.append(msg("std_msgs/msg/Float32MultiArray", layout=layout,
                        data=np.asarray(stored.T, np.float32).reshape(-1)))  # column-major of stored
    info = msg("grid_map_msgs/msg/GridMapInfo", resolution=res, length_x=lx, length_y=ly,
               pose=msg("geometry_msgs/msg/Pose", position=msg("geometry_msgs/msg/Point", x=cx, y=cy, z=0.0),
                        orientation=msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)))
    gm = msg(GRID_MAP, header=header(t_s, "odom"), info=info, layers=list(layers), basic_layers=["elevation"],
             data=data, outer_start_index=start[0], inner_start_index=start[1])
    with BagWriter(topic_bag) as bag:
        bag.write("/elevation_mapping/elevation_map_raw", t_s, gm)
        bag.write("/elevation_mapping/other", t_s, msg("std_msgs/msg/String", data="x"))
    return topic_bag


def _ridge(x, y):
    return 0.05 * x + 0.02 * y


def test_gridmap_from_em_cupy_layout_lands_on_the_m4jax_grid(tmp_path):
    bag = _em_cupy_gridmap(tmp_path / "em", _ridge)
    d = gridmap.read_bag(bag)
    assert d.grid == GridSpec(0.25, (16, 20), (3.0 - 2.5, -1.0 - 2.0)) and d.frame_id == "odom"
    xs, ys = d.grid.cell_centers()
    h, valid = gridmap.elevation_layer(d)
    assert valid.sum() == 16 * 20 - 9 and not valid[-3:, -3:].any()  # largest x and y is the top-right corner
    np.testing.assert_allclose(h[valid], _ridge(xs, ys)[valid], atol=1e-6)
    assert d.basic_layers == ("elevation",) and abs(d.stamp_s - 2.0) < 1e-9
    from m4jax.viewer.io import load_map  # the viewer's --map opens the same bag

    m = load_map(bag)
    assert m.grid == d.grid and (m.valid == valid).all()
    np.testing.assert_array_equal(m.height, h)


def test_gridmap_bag_plans_end_to_end_and_view_opens_the_saved_plan(tmp_path, capsys):
    from m4jax.interop import planfile
    from m4jax.planning.cli import main
    from m4jax.viewer.io import load_plan

    # 30 x 30 cells at 0.1 m: the shape tests/test_cli_hostile.py plans on, so one compile serves both
    bag = _em_cupy_gridmap(tmp_path / "em", lambda x, y: 0.0 * x, n_x=30, n_y=30, res=0.1, centre=(1.5, 1.5))
    save = tmp_path / "plan.npz"
    rc = main(["--heightmap", str(bag), "--start", "0.6,1.5", "--goal", "2.4,1.5", "--modes", "drive",
               "--save", str(save), "--json", "--bag", str(tmp_path / "out_bag")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["reachable"]
    f = planfile.read(save)
    msgs = dict(_rosbags_messages(tmp_path / "out_bag"))
    assert set(msgs) == {"/m4jax/plan", "/m4jax/plan/modes", "/m4jax/costmap/drive", "/m4jax/map"}
    np.testing.assert_array_equal([[q.pose.position.x, q.pose.position.y, q.pose.position.z]
                                   for q in msgs["/m4jax/plan"].poses], f.waypoints)
    occ = np.asarray(msgs["/m4jax/costmap/drive"].data).reshape(30, 30)
    np.testing.assert_array_equal(occ == -1, ~f.valid)  # unknown cells stay unknown
    assert f.frame_id == "odom" and f.grid.resolution == 0.1 and np.allclose(f.grid.origin, (0.0, 0.0), atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out["path"]["waypoints"]), f.waypoints)
    assert tuple(out["path"]["modes"]) == f.modes and out["path"]["frame_id"] == "odom"
    np.testing.assert_array_equal(out["path"]["times_s"], f.times_s)
    assert f.valid is not None and not f.valid[-3:, -3:].any()
    m, p = load_plan(save)
    np.testing.assert_array_equal(p.waypoints, f.waypoints)
    assert m.grid == f.grid and p.modes == f.modes


def test_wrong_message_types_and_missing_topics_are_named(tmp_path):
    bag = _em_cupy_gridmap(tmp_path / "em", _ridge)
    with pytest.raises(ValueError, match=r"'/elevation_mapping/other' is std_msgs/msg/String, expected grid_map_msgs"):
        gridmap.read_bag(bag, "/elevation_mapping/other")
    with pytest.raises(ValueError, match=r"no topic '/nope'; the bag's topics are /elevation_mapping"):
        gridmap.read_bag(bag, "/nope")
    with pytest.raises(ValueError, match="expected a nav_msgs/msg/Path"):
        path_msg.from_messages(msg("std_msgs/msg/String", data=""))
    p, _ = path_msg.to_messages(PLAN, "map", 0.0)
    p.poses[3].header.stamp = p.poses[1].header.stamp
    with pytest.raises(ValueError, match="Path stamps are not monotonic: pose 3"):
        path_msg.from_messages(p)


def _tf_bag(path, stamps_tf, stamps_cloud, reverse_tf=False):
    """/tf (odom -> base_link, moving and turning), /tf_static (base_link -> camera), clouds in 'camera'."""
    from m4jax.interop.ros_messages import transform_msg
    from m4jax.mapping.io import write_bag  # noqa: F401  (the existing writer stays importable)

    def body(t):
        return np.array([np.cos(0.2 * t), 0, 0, np.sin(0.2 * t), 1.0 * t, 0.5 * t, 0.1])

    cam = np.array([np.cos(-0.3), 0, np.sin(-0.3), 0, 0.2, 0.0, 0.5])  # pitched down 0.6 rad, forward and up
    tf = lambda t, parent, child, row: msg("geometry_msgs/msg/TransformStamped", header=header(t, parent),  # noqa: E731
                                           child_frame_id=child, transform=transform_msg(row))
    pts = np.array([[0.0, 0.0, 1.0], [0.1, 0.2, 2.0]], np.float32)
    fields = [msg("sensor_msgs/msg/PointField", name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    with BagWriter(path) as bag:
        bag.write("/tf_static", 0.0, msg("tf2_msgs/msg/TFMessage", transforms=[tf(0.0, "base_link", "camera", cam)]))
        order = stamps_tf[::-1] if reverse_tf else stamps_tf
        for k, t in enumerate(order):
            bag.write("/tf", float(stamps_tf[k]), msg("tf2_msgs/msg/TFMessage", transforms=[tf(t, "odom", "base_link", body(t))]))
        for t in stamps_cloud:
            bag.write("/points", t, msg("sensor_msgs/msg/PointCloud2", header=header(t, "camera"), height=1, width=2,
                                        fields=fields, is_bigendian=False, point_step=12, row_step=24,
                                        data=pts.view(np.uint8).reshape(-1), is_dense=True))
    return body, cam


def test_bag_poses_come_from_tf_and_tf_static_interpolated(tmp_path):
    from m4jax.mapping.io import read_bag

    stamps = np.arange(0.0, 2.01, 0.5)
    body, cam = _tf_bag(tmp_path / "tf", stamps, [0.25, 1.1, 1.9, 3.0])
    frames, report = read_bag(tmp_path / "tf", "/points", "/tf", max_dt=0.1)
    assert report == {"clouds": 4, "poses": 6, "matched": 3, "skipped": 1}  # 3.0 s is past the last /tf sample
    rows = np.array([body(t) for t in stamps])
    rot = Slerp(stamps, Rotation.from_quat(rows[:, [1, 2, 3, 0]]))
    for f, t in zip(frames, [0.25, 1.1, 1.9]):
        trans = np.array([np.interp(t, stamps, rows[:, k]) for k in (4, 5, 6)])
        q = rot([t]).as_quat()[0]
        body_t = jaxlie.SE3(np.array([q[3], *q[:3], *trans]))
        want = (body_t @ jaxlie.SE3(cam)).wxyz_xyz
        np.testing.assert_allclose(f.pose, np.asarray(want) * np.sign(want[0]) * np.sign(f.pose[0]), atol=1e-5)
        assert abs(f.stamp - t) < 1e-9
    with pytest.raises(ValueError, match=r"TF has no frame 'lidar'.*base_link, camera, odom"):
        read_bag(tmp_path / "tf", "/points", "/tf", tf_child="lidar")
    _tf_bag(tmp_path / "back", stamps, [0.25], reverse_tf=True)
    with pytest.raises(ValueError, match="odom -> base_link: stamps are not monotonic"):
        read_bag(tmp_path / "back", "/points", "/tf")
    with pytest.raises(ValueError, match=r"'/tf' is tf2_msgs/msg/TFMessage, expected sensor_msgs/msg/PointCloud2"):
        read_bag(tmp_path / "tf", "/tf", "/tf")


def test_run_log_replays_as_a_bag(tmp_path):
    from m4jax.loop.log import RunRecorder
    from m4jax.terrain import Terrain

    g = GridSpec(0.5, (4, 4))
    rec = RunRecorder(tmp_path / "run.npz", Terrain("t", np.zeros((4, 4), np.float32), g, (0.5, 0.5), (1.5, 1.5)))
    for k in range(3):
        # run-log poses are x y z qw qx qy qz
        rec.frame(0.1 * k, np.array([0.1 * k, 0.2, 0.3, np.cos(0.1 * k), 0, 0, np.sin(0.1 * k)]), "drive", "drive", 0, 0)
        rec.points(np.array([[k, 0.0, 0.0]], np.float32))
    rec.plans.append((0.05, 1.0, np.array([[0.5, 0.5, 0], [1.5, 1.5, 0]], np.float32), ["drive", "drive"]))
    rec.map_snapshot(0.15, np.ones((4, 4)), np.eye(4, dtype=bool))
    rec.flush()
    out = write_run_bag(tmp_path / "run.npz", tmp_path / "run_bag")
    raw = _mcap_messages(out)
    assert [t for t, *_ in raw].count("/tf") == 3 and [t for t, *_ in raw].count("/m4jax/run/points") == 3
    assert [lt for *_, lt, _ in raw] == sorted(lt for *_, lt, _ in raw)
    msgs = _rosbags_messages(out)
    tfs = [m.transforms[0] for t, m in msgs if t == "/tf"]
    for k, tr in enumerate(tfs):
        r = tr.transform
        np.testing.assert_allclose([r.translation.x, r.rotation.w, r.rotation.z], [0.1 * k, np.cos(0.1 * k), np.sin(0.1 * k)])
    (gm,) = [m for t, m in msgs if t == "/m4jax/map"]
    e = gridmap.from_message(gm).layers["elevation"]
    np.testing.assert_array_equal(np.isfinite(e), np.eye(4, dtype=bool))


def test_export_cli_and_refused_targets(tmp_path, capsys):
    from m4jax.cli import main
    from m4jax.interop import planfile

    (tmp_path / "file").write_text("x")
    assert main(["export", "--run", str(tmp_path / "none.npz"), "--out", str(tmp_path / "b")]) == 66
    assert main(["export", "--run", str(tmp_path / "file"), "--out", str(tmp_path / "file")]) == 74
    assert "is not a rosbag2 folder" in capsys.readouterr().err
    # the plan file of an older `plan --save` (path + path_modes) still opens
    np.savez(tmp_path / "old.npz", elevation=np.zeros((3, 3), np.float32), path=np.array([[0.1, 0.1, 0], [0.2, 0.1, 1]]),
             path_modes=np.array([0, 1], np.int32), mode_names=np.array(["drive", "fly"]), resolution=0.5)
    f = planfile.read(tmp_path / "old.npz")
    assert f.modes == ("drive", "fly") and f.segment.tolist() == [0, 1] and f.frame_id == "map"
    np.savez(tmp_path / "older.npz", elevation=np.zeros((3, 3)), path=np.zeros((1, 3)), path_modes=np.zeros(1, int),
             mode_names=np.array(["drive"]))
    with pytest.raises(ValueError, match="stores no resolution or origin; run `m4jax plan ... --save` again"):
        planfile.read(tmp_path / "older.npz")
