"""The Python package against the properties it promises: SI units, numpy shapes, a Jacobian
equal to finite differences, reaches that the description confirms, schemas that recover a
known body, errors that name their field, and the interpreter released while Rust works."""

import math
import pathlib
import threading

import numpy as np
import pytest

import bodyschema

ROOT = pathlib.Path(__file__).resolve().parents[2]
UR5 = ROOT / "tests" / "fixtures" / "urdf" / "ur5.urdf"


@pytest.fixture(scope="module")
def icub():
    return bodyschema.Body("icub", chain="right_arm_torso", exact=True)


@pytest.fixture(scope="module")
def ur5():
    return bodyschema.Body(urdf=str(UR5), base="base_link", tip="tool0")


def test_shapes_and_units(icub):
    assert icub.dof == 10 and icub.knowledge == "exact"
    assert icub.point_names == ["r_palm"]
    assert icub.limits.shape == (10, 2)
    assert np.all(icub.limits[:, 0] < icub.limits[:, 1])
    q = icub.random_postures(7, seed=3)
    assert q.shape == (7, 10)
    assert np.all((q >= icub.limits[:, 0]) & (q <= icub.limits[:, 1]))
    x = icub.fk(q)
    assert x.shape == (7, 1, 3)
    assert icub.fk(q[0]).shape == (1, 3)
    # Metres: the iCub's hand is within 0.6 m of its root.
    assert np.all(np.linalg.norm(x, axis=-1) < 0.6)
    np.testing.assert_allclose(icub.fk(q), icub.true_fk(q), atol=1e-12)
    assert icub.jacobian(q).shape == (7, 3, 10)
    assert icub.jacobian(q[0]).shape == (3, 10)


@pytest.mark.parametrize("which", ["icub", "ur5"])
def test_jacobian_is_the_derivative_of_fk(which, icub, ur5):
    body = {"icub": icub, "ur5": ur5}[which]
    h = 1e-6
    for q in body.random_postures(5, seed=11):
        # Stay inside the limits for the central difference.
        q = np.clip(q, body.limits[:, 0] + 2 * h, body.limits[:, 1] - 2 * h)
        j = body.jacobian(q)
        fd = np.empty_like(j)
        for c in range(body.dof):
            dq = np.zeros(body.dof)
            dq[c] = h
            fd[:, c] = (body.fk(q + dq) - body.fk(q - dq)).reshape(-1) / (2 * h)
        np.testing.assert_allclose(j, fd, atol=1e-7)


def test_reach_is_confirmed_by_the_description(icub):
    targets = icub.fk(icub.random_postures(300, seed=5))[:, 0]
    r = icub.reach(targets)
    assert len(r) == 300
    assert r.q.shape == (300, 10) and r.point.shape == (300, 3)
    miss = np.linalg.norm(r.true_point - targets, axis=1)
    ok = r.reached & (miss <= 1e-3)
    # The exact body reaches about all of them (2,000-target runs: 99.9 %); margin left.
    assert ok.mean() >= 0.95, ok.mean()
    # The reported point is the body model's FK of the reported posture.
    np.testing.assert_allclose(icub.fk(r.q)[:, 0], r.point, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(r.point - targets, axis=1)[r.reached],
                               r.residual[r.reached], atol=1e-9)
    assert np.all((r.q >= icub.limits[:, 0] - 1e-12) & (r.q <= icub.limits[:, 1] + 1e-12))
    assert set(r.verdict) <= {"reached", "out_of_reach"}
    assert all((v == "reached") == bool(k) for v, k in zip(r.verdict, r.reached))


def test_reach_from_a_given_start_and_one_target(icub):
    start = icub.random_postures(1, seed=9)[0]
    target = icub.fk(icub.random_postures(1, seed=10)[0])[0]
    r = icub.reach(target, start=start)
    assert len(r) == 1 and r.reached[0]
    assert np.linalg.norm(r.true_point[0] - target) <= 1e-3


def test_urdf_body_reaches(ur5):
    assert ur5.dof == 6 and ur5.knowledge == "exact"
    targets = ur5.fk(ur5.random_postures(200, seed=2))[:, 0]
    r = ur5.reach(targets)
    miss = np.linalg.norm(r.true_point - targets, axis=1)
    assert (r.reached & (miss <= 1e-3)).mean() >= 0.9


def test_the_shipped_schema_is_the_default(icub):
    body = bodyschema.Body("icub")
    assert body.knowledge == "schema"
    targets = icub.fk(icub.random_postures(100, seed=21))[:, 0]
    r = body.reach(targets)
    miss = np.linalg.norm(r.true_point - targets, axis=1)
    # The shipped chain schema is within 0.1 mm of the description over the whole range.
    assert (r.reached & (miss <= 1e-3)).mean() >= 0.9


def test_imagine_returns_the_motion(icub):
    target = icub.fk(icub.random_postures(1, seed=4)[0])[0]
    im = icub.imagine(target, rate=200.0)
    assert im.trusted and im.feasible
    assert im.q.shape[1] == 10 and im.points.shape[1:] == (1, 3)
    assert im.q.shape[0] == im.t.shape[0] >= 200
    assert np.all(np.diff(im.t) > 0) and math.isclose(im.t[-1], 1.0)
    np.testing.assert_allclose(im.q[-1], im.result.q[0])
    np.testing.assert_allclose(im.points[-1, 0], im.result.point[0])
    # The motion starts at the start posture and every sample is the model's FK of its posture.
    np.testing.assert_allclose(im.q[0], icub.start, atol=0.1)
    np.testing.assert_allclose(icub.fk(im.q), im.points, atol=1e-9)


def test_pose_goals_meet_the_orientation():
    body = bodyschema.Body("icub", chain="right_arm_torso", exact=True, pose_goals=0.1)
    assert body.point_names == ["r_palm", "r_palm+x", "r_palm+y", "r_palm+z"]
    x = body.fk(body.random_postures(40, seed=8))
    p = x[:, 0]
    # The hand frame's rotation from the markers, then its quaternion (w, x, y, z).
    quats = []
    for k in range(len(x)):
        r = ((x[k, 1:] - x[k, 0]) / 0.1).T
        w = math.sqrt(max(0.0, 1 + np.trace(r))) / 2
        quats.append([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                      (r[1, 0] - r[0, 1]) / (4 * w)])
    res = body.reach_pose(p, np.array(quats))
    within = (np.linalg.norm(res.true_point - p, axis=1) <= 1e-3) & (
        np.degrees(res.true_orientation_error) <= 1.0)
    # The report's 1,000-goal run: 100 %; margin left for 40 goals.
    assert within.mean() >= 0.85, within.mean()
    down = body.reach_pose(p[:5], axis="z", toward=[0.0, 0.0, -1.0])
    assert down.orientation_error.shape == (5,)


def test_pose_goals_end_within_the_pose_tolerance():
    body = bodyschema.Body("staubli-tx90l", chain="arm", exact=True, pose_goals=0.1)
    p = np.array([[0.6, 0.1, 0.3], [0.5, -0.2, 0.4]])
    res = body.reach_pose(p, axis="z", toward=[0.0, 0.0, -1.0])
    # By its own numbers, the body model's: the default 1e-5 m and 1e-5 rad.
    assert list(res.verdict) == ["reached"] * 2, res.verdict
    assert np.linalg.norm(res.point - p, axis=1).max() <= 1e-5
    assert res.orientation_error.max() <= 1e-5
    np.testing.assert_allclose(body.fk(res.q)[:, 0], res.point, atol=1e-12)
    loose = body.reach_pose(p, axis="z", toward=[0.0, 0.0, -1.0], tolerance_m=1e-3,
                            tolerance_rad=1e-2)
    assert loose.orientation_error.max() <= 1e-2
    for kw, v in [("tolerance_m", 0.0), ("tolerance_m", np.nan), ("tolerance_rad", -1.0),
                  ("tolerance_rad", 1e-12)]:
        with pytest.raises(ValueError) as e:
            body.reach_pose(p, axis="z", toward=[0.0, 0.0, -1.0], **{kw: v})
        assert e.value.field == kw and kw in str(e.value), (kw, v, e.value)


def test_a_pose_path_is_followed_on_one_branch_or_says_where_it_breaks():
    body = bodyschema.Body("staubli-tx90l", chain="arm", exact=True, pose_goals=0.1)
    # 26 goals 4 mm apart along x, the tool pointing down.
    p = np.stack([np.linspace(0.6, 0.5, 26), np.full(26, 0.1), np.full(26, 0.3)], axis=1)
    res, jumps, broken = body.reach_pose_path(p, axis="z", toward=[0.0, 0.0, -1.0])
    assert broken is None, broken
    assert len(res.verdict) == 26 and list(res.verdict) == ["reached"] * 26
    assert np.linalg.norm(res.point - p, axis=1).max() <= 1e-5
    assert res.orientation_error.max() <= 1e-5
    # A 4 mm step moves no joint of a 1 m arm by a tenth of a radian.
    assert jumps[0] == 0.0 and max(jumps[1:]) < 0.1, jumps
    far = np.stack([np.linspace(0.6, 3.0, 601), np.full(601, 0.1), np.full(601, 0.3)], axis=1)
    res, jumps, broken = body.reach_pose_path(far, axis="z", toward=[0.0, 0.0, -1.0])
    assert broken is not None and f"goal {len(res.verdict)} " in broken, broken
    assert 0 < len(res.verdict) < 601 and len(jumps) == len(res.verdict)


def test_babble_train_recovers_the_body(tmp_path, icub):
    data = bodyschema.babble(icub, 400, seed=2)
    assert len(data) == 400 and data.q.shape == (400, 10) and data.points.shape == (400, 1, 3)
    np.testing.assert_allclose(icub.fk(data.q), data.points, atol=1e-12)
    seen = []
    schema = bodyschema.train(data, body=icub, progress=seen.append)
    assert schema.kind == "chain"
    assert seen and "start" in seen[0]
    # Scored and recorded as `bodyschema train` does: fresh postures against the description.
    record = schema.training
    assert record["whole_range_rmse_mm"] < 1e-3, record
    assert "400 samples" in record["data"] and "Python" in record["command"]
    learnt = bodyschema.Body("icub", chain="right_arm_torso", schema=schema)
    q = icub.random_postures(200, seed=77)
    # Noiseless data: the chain schema recovers the body to far below a micrometre.
    assert np.abs(learnt.fk(q) - icub.fk(q)).max() < 1e-6
    path = tmp_path / "icub.safetensors"
    schema.save(path)
    again = bodyschema.Body("icub", chain="right_arm_torso", schema=str(path))
    np.testing.assert_array_equal(again.fk(q), learnt.fk(q))
    assert bodyschema.Schema.load(path).point_names == ["r_palm"]
    data.save(tmp_path / "d.csv")
    back = bodyschema.Dataset.load(tmp_path / "d.csv")
    np.testing.assert_allclose(back.q, data.q, atol=1e-9)


def test_mlp_training_reports_each_epoch_and_stops_when_asked(icub):
    data = bodyschema.babble(icub, 300, seed=3)
    epochs = []

    def progress(info):
        epochs.append(info["epoch"])
        return len(epochs) < 3

    schema = bodyschema.train(data, "mlp", hidden=[8], epochs=50, progress=progress)
    assert epochs == [1, 2, 3]
    assert schema.kind == "mlp" and schema.n_params == 10 * 8 + 8 + 8 * 3 + 3


def test_errors_name_their_field(icub, tmp_path):
    def field_of(call):
        with pytest.raises(bodyschema.BodySchemaError) as e:
            call()
        return e.value.field

    assert field_of(lambda: icub.reach([[1.0, 2.0]])) == "targets"
    assert field_of(lambda: icub.reach([[np.nan, 0, 0]])) == "targets"
    assert field_of(lambda: icub.reach("abc")) == "targets"
    assert field_of(lambda: icub.fk([np.inf] * 10)) == "q"
    assert field_of(lambda: icub.fk(np.zeros((2, 9)))) == "q"
    assert field_of(lambda: bodyschema.Body("icubb")) == "robot"
    assert field_of(lambda: bodyschema.Body("icub", chain="nope")) == "chain"
    assert field_of(lambda: bodyschema.Body(urdf=str(UR5), tip="tool0")) == "base"
    assert field_of(lambda: bodyschema.Body("icub", exact=True, schema="x")) == "exact"
    assert field_of(lambda: icub.imagine([0.1, 0.1, 0.1], rate=0.0)) == "rate"
    assert field_of(lambda: icub.random_postures(10**9)) == "count"
    assert field_of(lambda: icub.reach_pose([[0.1, 0.1, 0.1]], axis="z", toward=[0, 0, -1])) \
        == "positions"
    assert field_of(lambda: bodyschema.train(bodyschema.babble(icub, 20), "tree")) == "kind"
    assert field_of(lambda: bodyschema.train(bodyschema.babble(icub, 20), epochs=5)) == "epochs"
    assert field_of(lambda: bodyschema.train(bodyschema.babble(icub, 20), "mlp", hidden=[0])) \
        == "hidden"
    with pytest.raises(bodyschema.BodySchemaError) as e:
        icub.reach([[-0.3, 0.1, 0.05]], start=np.full(10, 9.0))
    assert e.value.field == "start" and e.value.joint
    with pytest.raises(OSError):
        bodyschema.Schema.load(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a schema")
    assert field_of(lambda: bodyschema.Schema.load(bad)) == "path"


def test_whole_numbers_and_arrays_are_refused_naming_the_argument(icub):
    def error_of(call):
        with pytest.raises(bodyschema.BodySchemaError) as e:
            call()
        return e.value.field, str(e.value)

    # Negative, huge or fractional counts and seeds: not OverflowError or TypeError.
    field, message = error_of(lambda: icub.random_postures(-1))
    assert field == "count" and "-1 is negative" in message
    field, message = error_of(lambda: icub.random_postures(2**200))
    assert field == "count" and "over 2**64 - 1" in message and len(message) < 120
    assert error_of(lambda: icub.random_postures(2.5))[0] == "count"
    assert error_of(lambda: icub.random_postures(3, seed=-5))[0] == "seed"
    assert error_of(lambda: bodyschema.Body("icub", restarts=-1))[0] == "restarts"
    assert error_of(lambda: bodyschema.Body("icub", seed=-1))[0] == "seed"
    assert error_of(lambda: bodyschema.babble(icub, -3))[0] == "samples"
    data = bodyschema.babble(icub, 20)
    assert error_of(lambda: bodyschema.train(data, "mlp", hidden=[-8]))[0] == "hidden"
    assert error_of(lambda: bodyschema.train(data, "mlp", epochs=-1))[0] == "epochs"
    assert error_of(lambda: bodyschema.train(data, seed=-1))[0] == "seed"
    assert icub.random_postures(np.int64(2), seed=np.uint8(3)).shape == (2, 10)
    assert icub.random_postures.__text_signature__ == "($self, count, seed=1)"
    # A complex array keeps no imaginary part silently; None is not NaN of shape (1,).
    field, message = error_of(lambda: icub.fk(np.zeros(10) + 1j))
    assert field == "q" and "complex" in message
    field, message = error_of(lambda: icub.fk(None))
    assert field == "q" and "None" in message and "shape" not in message
    field, message = error_of(lambda: icub.fk(np.array(0.5)))
    assert field == "q" and "shape []" in message
    assert error_of(lambda: icub.fk(np.array([None] * 10)))[0] == "q"
    assert error_of(lambda: icub.reach([[1 + 2j, 0, 0]]))[0] == "targets"
    # Integer and float32 arrays are still numbers.
    np.testing.assert_allclose(icub.fk(np.zeros(10, dtype=np.int32)), icub.fk(np.zeros(10)))
    np.testing.assert_allclose(icub.fk(np.zeros(10, dtype=np.float32)), icub.fk(np.zeros(10)))


def test_reach_releases_the_interpreter(icub):
    targets = icub.fk(icub.random_postures(6000, seed=6))[:, 0]
    done = threading.Event()

    def work():
        icub.reach(targets)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    spins = 0
    while not done.is_set():
        spins += 1
    t.join()
    # With the interpreter held by the reach this loop could not run at all while it works.
    assert spins > 10_000, spins


def test_read_targets_reads_the_reach_commands_csv(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("r_palm_x,r_palm_y,r_palm_z\n-300,100,50\n-280,120,40\n")
    t = bodyschema.read_targets(path, ["r_palm"])
    np.testing.assert_allclose(t, [[[-0.3, 0.1, 0.05]], [[-0.28, 0.12, 0.04]]])
    path.write_text("x,y,z\n-300,1e9,50\n")
    with pytest.raises(bodyschema.BodySchemaError) as e:
        bodyschema.read_targets(path, ["r_palm"])
    assert e.value.field == "path" and "line 2, column 'y'" in str(e.value)
    with pytest.raises(OSError):
        bodyschema.read_targets(tmp_path / "missing.csv", ["r_palm"])


def test_a_looker_chooses_where_to_look_and_knows_how_sure_it_is(ur5):
    # The robot: the UR5 as described, its tool point seen with 1 mm of noise per axis.
    rng = np.random.default_rng(3)
    looker = bodyschema.Looker(ur5, batch=4, candidates=300, seed=2)
    first = looker.next(4)
    assert first.shape == (4, 6)
    while looker.looks < 48:
        for q in looker.next(4):
            looker.add(q, ur5.true_fk(q) + rng.normal(0.0, 1e-3, (1, 3)))
    looker.add(first[0], None)  # a frame the camera missed still counts as a look
    assert looker.looks == 49 and len(looker.dataset()) == 48
    o = looker.observability()
    assert o["rank"] == o["numbers"] == 27 and o["unidentified"] == []
    schema = looker.schema()
    body = bodyschema.Body(urdf=str(UR5), base="base_link", tip="tool0", schema=schema)
    assert body.observability()["rank"] == 27
    q = ur5.random_postures(100, seed=5)
    err_mm = np.linalg.norm(body.fk(q) - ur5.true_fk(q), axis=-1)[:, 0] * 1e3
    predicted = [body.predicted_error(p)[0] for p in q]
    sigma = math.sqrt(np.mean([e["sigma_mm"] ** 2 for e in predicted]))
    # The error the schema expects is the error it makes, within a factor of 2.
    rmse = math.sqrt(np.mean(err_mm**2))
    assert 0.5 < rmse / sigma < 2.0, (rmse, sigma)
    assert all(e["p95_mm"] > e["sigma_mm"] and not e["unidentified"] for e in predicted)
    assert ur5.predicted_error(q[0]) is None  # the exact body has no posterior
    with pytest.raises(bodyschema.BodySchemaError, match="seen"):
        looker.add(q[0], np.zeros((2, 3)))
    with pytest.raises(bodyschema.BodySchemaError, match="not finite"):
        looker.add(q[0], np.full((1, 3), np.nan))
    with pytest.raises(bodyschema.BodySchemaError, match="count"):
        looker.next(0)


def test_a_looker_told_each_sightings_covariance_weighs_it(ur5):
    # Each look's noise is 5 mm along one axis and 0.3 mm along the others, the axis turning
    # from look to look: told which, the fit trusts each sighting where it is sharp.
    def learn(told):
        rng = np.random.default_rng(4)
        looker = bodyschema.Looker(ur5, active=False, seed=5)
        k = 0
        while looker.looks < 40:
            for q in looker.next(4):
                sigma = np.full(3, 0.3e-3)
                sigma[k % 3] = 5e-3
                k += 1
                seen = ur5.true_fk(q) + rng.normal(0.0, 1.0, (1, 3)) * sigma
                cov = np.diag(sigma**2)[None] if told else None
                looker.add(q, seen, cov)
        body = bodyschema.Body(
            urdf=str(UR5), base="base_link", tip="tool0", schema=looker.schema()
        )
        q = ur5.random_postures(100, seed=6)
        err = np.linalg.norm(body.fk(q) - ur5.true_fk(q), axis=-1)
        return math.sqrt(np.mean(err**2))

    plain, weighed = learn(False), learn(True)
    assert weighed < 0.6 * plain, (weighed, plain)
    looker = bodyschema.Looker(ur5, active=False, seed=5)
    q = looker.next(1)[0]
    with pytest.raises(bodyschema.BodySchemaError, match="covariance"):
        looker.add(q, ur5.true_fk(q), np.eye(3))
    with pytest.raises(bodyschema.BodySchemaError, match="positive definite"):
        looker.add(q, ur5.true_fk(q), -np.eye(3)[None])


def test_a_looker_focuses_on_named_points_and_refuses_unknown_ones(ur5):
    looker = bodyschema.Looker(ur5, batch=2, candidates=100, seed=1, focus_points=["tool0"])
    assert looker.next(2).shape == (2, 6)
    with pytest.raises(bodyschema.BodySchemaError, match="no point 'hand'") as e:
        bodyschema.Looker(ur5, focus_points=["hand"])
    assert e.value.field == "focus_points" and "tool0" in str(e.value)
    with pytest.raises(bodyschema.BodySchemaError, match="no point named"):
        bodyschema.Looker(ur5, focus_points=[])
    with pytest.raises(bodyschema.BodySchemaError, match="active=True"):
        bodyschema.Looker(ur5, active=False, focus_points=["tool0"])


def test_a_looker_fits_under_the_descriptions_stated_tolerances(ur5):
    # The UR5 as described, seen with 1 mm noise: the prior keeps the fit near the description.
    rng = np.random.default_rng(4)
    tol = {"zero_offset_deg": 0.3, "origin_mm": 2.0, "origin_deg": 0.3}
    looker = bodyschema.Looker(ur5, batch=4, candidates=200, seed=3, tolerance=tol)
    while looker.looks < 32:
        for q in looker.next(4):
            looker.add(q, ur5.true_fk(q) + rng.normal(0.0, 1e-3, (1, 3)))
    body = bodyschema.Body(urdf=str(UR5), base="base_link", tip="tool0", schema=looker.schema())
    q = ur5.random_postures(50, seed=6)
    err_mm = np.linalg.norm(body.fk(q) - ur5.true_fk(q), axis=-1)[:, 0] * 1e3
    assert math.sqrt(np.mean(err_mm**2)) < 2.0
    with pytest.raises(bodyschema.BodySchemaError) as e:
        bodyschema.Looker(ur5, tolerance={"origin_mm": -1.0})
    assert e.value.field == "tolerance" and "origin_mm" in str(e.value)
    with pytest.raises(bodyschema.BodySchemaError) as e:
        bodyschema.Looker(ur5, tolerance={"bogus": 1.0})
    assert e.value.field == "tolerance.bogus"
    with pytest.raises(bodyschema.BodySchemaError) as e:
        bodyschema.Looker(ur5, tolerance={"origin_mm": "two"})
    assert e.value.field == "tolerance.origin_mm"


def test_a_looker_keeps_its_looks_in_the_cameras_view_and_its_links_apart(ur5):
    # A 20° camera: the tool must stay within the half-diagonal of its view, 16.4°, of its axis.
    pos, at = np.array([1.3, 0.9, 1.0]), np.array([0.0, 0.0, 0.25])
    cam = {"position": list(pos), "look_at": list(at), "fovy_deg": 20, "width": 640, "height": 480}
    axis = (at - pos) / np.linalg.norm(at - pos)

    def off_axis_deg(q):
        d = ur5.fk(q)[:, 0] - pos
        return np.degrees(np.arccos(d @ axis / np.linalg.norm(d, axis=-1)))

    looker = bodyschema.Looker(ur5, batch=4, candidates=200, seed=3, link_radius=0.03, camera=cam)
    made = []
    while looker.looks < 24:
        for q in looker.next(4):
            made.append(q)
            looker.add(q, ur5.true_fk(q))
    assert off_axis_deg(np.array(made)).max() < 16.4
    # Babbled without the camera, the tool leaves that view often.
    free = bodyschema.Looker(ur5, active=False, seed=3).next(100)
    assert (off_axis_deg(free) > 16.4).sum() >= 20
    for kw, field in [
        ({"camera": {**cam, "bogus": 1}}, "camera.bogus"),
        ({"camera": {k: v for k, v in cam.items() if k != "fovy_deg"}}, "camera.fovy_deg"),
        ({"camera": {**cam, "width": "wide"}}, "camera.width"),
        ({"camera": {**cam, "fovy_deg": 0.0}}, "camera"),
        ({"link_radius": -0.01}, "link_radius"),
    ]:
        with pytest.raises(bodyschema.BodySchemaError) as e:
            bodyschema.Looker(ur5, **kw)
        assert e.value.field == field, (kw, e.value.field, str(e.value))
