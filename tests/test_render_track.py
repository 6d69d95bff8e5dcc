"""Rendering virtual camera and OpenCV tracker: geometry, ground truth, precision, bad frames."""

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from episervo.control import ControllerConfig, EpipolarController, Phase
from episervo.errors import ConfigError
from episervo.frames import world_to_mirror
from episervo.tracking import PanoramicTracker, TrackerStatus
from episervo_sim.render import CatadioptricRenderer, build_scene
from episervo_sim.render.hall import HallScene, Pillar
from episervo_sim.scenario import load_scenario
from episervo_sim.track_eval import score_initial_match
from episervo_sim.world import hall_scene


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def world(paper):
    cam = paper.camera.build()
    scene = build_scene(hall_scene(paper.world))
    return cam, scene, CatadioptricRenderer(cam, scene, paper.camera.height)


@pytest.fixture(scope="module")
def tracker(world, paper):
    cam, _, rend = world
    return PanoramicTracker(cam, rend.render(paper.goal))


def test_rendered_landmark_appears_where_project_puts_it(world, paper):
    cam, scene, _ = world
    # paint a black disc on a white patch of the x = +20 m wall at (y, z) = (2.0, 1.5) m
    sc = scene.scene
    t = sc.texels_per_m
    ox, oy = scene.vertical_offsets[0]
    cx, cy = ox + (2.0 + sc.half_y) * t, oy + (sc.height - 1.5) * t
    atlas = scene.atlas_bgr.copy()
    cv2.rectangle(
        atlas, (int(cx - 60), int(cy - 60)), (int(cx + 60), int(cy + 60)), (255, 255, 255), -1
    )
    cv2.circle(atlas, (int(round(cx)), int(round(cy))), 0, (0, 0, 0), -1)
    r = 5.0
    yy, xx = np.mgrid[-8:9, -8:9]
    disc = (xx**2 + yy**2) <= r * r
    patch = atlas[int(round(cy)) - 8 : int(round(cy)) + 9, int(round(cx)) - 8 : int(round(cx)) + 9]
    patch[disc] = 0
    # the disc's centre in texels is (round(cx), round(cy)): its world point
    U = (round(cx) - ox) / t
    Z = sc.height - (round(cy) - oy) / t
    landmark = np.array([[sc.half_x, U - sc.half_y, Z]])
    scene2 = type(scene)(
        **{
            **scene.__dict__,
            "atlas_bgr": atlas,
            "atlas_gray": cv2.cvtColor(atlas, cv2.COLOR_BGR2GRAY),
        }
    )
    rend = CatadioptricRenderer(cam, scene2, paper.camera.height)
    for pose in [(12.0, 0.0, 0.3), (8.0, 4.0, -1.0), (14.0, 3.0, 2.5)]:
        img = rend.render(pose).astype(float)
        m = cam.project(world_to_mirror(landmark, pose, paper.camera.height))[0]
        u0, v0 = int(round(m[0])), int(round(m[1]))
        win = img[v0 - 5 : v0 + 6, u0 - 5 : u0 + 6]
        w = np.clip(200.0 - win, 0, None)  # darkness inside the white patch
        vv, uu = np.mgrid[v0 - 5 : v0 + 6, u0 - 5 : u0 + 6]
        centroid = np.array([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()])
        assert np.linalg.norm(centroid - m) < 0.5, (pose, centroid, m)


def test_ground_truth_projects_back_to_its_pixel(world):
    cam, _, rend = world
    rng = np.random.default_rng(0)
    r = rng.uniform(60, cam.rim_px - 2, 400)
    a = rng.uniform(-np.pi, np.pi, 400)
    px = np.column_stack([cam.cx + r * np.cos(a), cam.cy + r * np.sin(a)])
    pose = (-3.0, 5.0, 0.7)
    W = rend.world_points(pose, px)
    assert np.all(np.isfinite(W))
    back = cam.project(world_to_mirror(W, pose, rend.height))
    np.testing.assert_allclose(back, px, atol=1e-6)
    gt = rend.ground_truth(pose)
    assert np.isnan(gt[0, 0]).all() and np.isfinite(gt[320, 420]).all()


def test_ground_truth_of_the_whole_image_sees_the_pillars():
    """The ground truth of many rays at once equals the same rays cast one by one, pillars
    included (a cast over arbitrary azimuths tests every pillar on every ray)."""
    wh = load_scenario("warehouse")
    cam = wh.camera.build()
    scene = build_scene(hall_scene(wh.world))
    rend = CatadioptricRenderer(cam, scene, wh.camera.height)
    qx, qy, r = scene.pillar_xyr[0]
    pose = (qx - r - 1.0, qy, 0.3)  # a metre from the first pillar
    rng = np.random.default_rng(1)
    rad = rng.uniform(60, cam.rim_px - 2, 600)
    a = rng.uniform(-np.pi, np.pi, 600)
    px = np.column_stack([cam.cx + rad * np.cos(a), cam.cy + rad * np.sin(a)])
    together = rend.world_points(pose, px)
    one_by_one = np.vstack([rend.world_points(pose, p[None]) for p in px])
    np.testing.assert_allclose(together, one_by_one, atol=1e-9)
    on_pillar = np.abs(np.hypot(together[:, 0] - qx, together[:, 1] - qy) - r) < 1e-6
    assert on_pillar.sum() > 20, on_pillar.sum()


def test_render_is_deterministic_and_masked(world):
    cam, _, rend = world
    a, b = rend.render((1.0, 2.0, 0.5)), rend.render((1.0, 2.0, 0.5))
    assert a.dtype == np.uint8 and a.shape == (cam.height, cam.width)
    assert np.array_equal(a, b)
    assert a[0, 0] == 0 and a[5, 5] == 0  # outside the rim
    assert a[320, 560].item() > 0
    assert rend.render((1.0, 2.0, 0.5001)).tobytes() != a.tobytes()


@pytest.mark.parametrize("name, colour", [("paper", False), ("warehouse", False), ("paper", True)])
def test_the_compiled_pass_renders_what_the_opencv_passes_render(name, colour):
    """The renderer's compiled coordinate pass against its reference, the OpenCV passes over
    full-image maps, at poses over the hall: the same image but for float rounding of a
    coordinate, which moves a pixel by one grey level at most, and rarely."""
    sc = load_scenario(name)
    cam = sc.camera.build()
    rend = CatadioptricRenderer(
        cam, build_scene(hall_scene(sc.world)), sc.camera.height, colour=colour
    )
    rng = np.random.default_rng(5)
    poses = [sc.goal, sc.start] + [
        (sc.goal[0] + dx, sc.goal[1] + dy, th)
        for dx, dy, th in zip(rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4))
    ]
    differ = 0
    for pose in poses:
        a, b = rend.render(pose), rend.render_passes(pose)
        assert a.shape == b.shape and a.dtype == b.dtype == np.uint8
        d = np.abs(a.astype(np.int16) - b)
        assert d.max() <= 1, (pose, int(d.max()))
        differ += int(np.count_nonzero(d))
        assert np.count_nonzero(a) > 0.5 * a.size  # the image circle is drawn
    assert differ <= 1e-3 * a.size * len(poses), differ


def test_the_compiled_pass_compiles_without_a_writable_cache(monkeypatch):
    """Where numba finds no writable cache directory (a read-only install and home) it
    refuses ``cache=True`` at decoration; the kernel then compiles in the process."""
    from numba import njit

    from episervo_sim.render import kernel

    asked = []

    def no_cache(*args, cache=False, **kw):
        asked.append(cache)
        if cache:
            raise RuntimeError("cannot cache function: no locator available")
        return njit(*args, **kw)

    monkeypatch.setattr(kernel, "njit", no_cache)

    def twice(x):
        return 2 * x

    f = kernel._compiled(twice)
    assert asked == [True, False]
    assert f(21) == 42 and f.py_func is twice  # compiled, not the Python function


def test_colour_and_pillars(paper):
    cam = paper.camera.build()
    scene = build_scene(HallScene(pillars=(Pillar(2.0, 0.0, 0.5),), seed=3))
    rend = CatadioptricRenderer(cam, scene, 1.0, colour=True)
    img = rend.render((0.0, 0.0, 0.0))
    assert img.shape == (cam.height, cam.width, 3)
    # the pillar 1.5 m ahead covers the horizon straight ahead: its ground truth is on it
    m = cam.project(np.array([[1.0, 0.0, 0.0]]))
    W = rend.world_points((0.0, 0.0, 0.0), m)
    assert math.hypot(W[0, 0] - 2.0, W[0, 1]) == pytest.approx(0.5, abs=1e-6)
    with pytest.raises(ConfigError, match="inside the pillar"):
        rend.render((2.1, 0.0, 0.0))


def test_initial_matching_at_the_paper_start(world, tracker, paper):
    _, _, rend = world
    s = score_initial_match(rend, tracker, paper.goal, paper.start)
    assert s.n_pairs >= 40 and s.within_2px >= 0.95, s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mutual_ratio_matches_equal_opencvs_brute_force_matcher(seed):
    """The tracker's matcher (one distance matrix for both directions) against OpenCV's
    BFMatcher run both ways: the same pairs on SIFT-like descriptors, half of them noisy
    copies of the other set (so the ratio and mutual tests both accept and refuse)."""
    from episervo.tracking.matching import mutual_ratio_matches

    rng = np.random.default_rng(seed)
    a = rng.integers(0, 120, (700, 128)).astype(np.float32)
    b = np.concatenate([a[:300] + rng.normal(0, 30, (300, 128)), rng.integers(0, 120, (500, 128))])
    b = b[rng.permutation(len(b))].astype(np.float32)
    m = cv2.BFMatcher(cv2.NORM_L2)
    best = {x.queryIdx: x.trainIdx for x in m.match(b, a)}
    want = [
        (p.queryIdx, p.trainIdx)
        for p, p2 in m.knnMatch(a, b, k=2)
        if p.distance < 0.8 * p2.distance and best[p.trainIdx] == p.queryIdx
    ]
    i, j = mutual_ratio_matches(a, b, 0.8)
    assert 50 < len(want) < 290, len(want)
    assert list(zip(i.tolist(), j.tolist())) == want


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mutual_ratio_matches_break_exact_ties_as_an_argmin_each_way(seed):
    """Exact ties: the same descriptor twice in a, b holding exact copies, and small integer
    descriptors, where distinct a lie at exactly the same distance from one b. The pairs are
    those of an argmin along each direction of the distance matrix, where the first of
    equals wins (also when that first one fails the ratio test)."""
    from episervo.tracking.matching import mutual_ratio_matches

    def reference(a, b, ratio):
        d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        j1, back, srt = np.argmin(d, axis=1), np.argmin(d, axis=0), np.sort(d, axis=1)
        ok = [i for i in range(len(a)) if srt[i, 0] < ratio**2 * srt[i, 1] and back[j1[i]] == i]
        return [(i, int(j1[i])) for i in ok]

    rng = np.random.default_rng(seed)
    a = rng.integers(0, 120, (400, 128)).astype(np.float32)
    a[200:260] = a[:60]  # 60 descriptors twice
    b = np.concatenate([a[rng.integers(0, 400, 150)], rng.integers(0, 120, (150, 128))])
    b = b[rng.permutation(len(b))].astype(np.float32)
    want = reference(a, b, 0.8)
    i, j = mutual_ratio_matches(a, b, 0.8)
    assert len(want) > 40, len(want)
    assert any(k < 60 for k, _ in want) and not any(200 <= k < 260 for k, _ in want)
    assert list(zip(i.tolist(), j.tolist())) == want
    # distinct descriptors at equal distances: the first a of a tie fails the ratio test
    a = np.array([[1, 0], [0, 1]], np.float32)
    b = np.array([[0, 0], [2, 0], [-100, -100]], np.float32)
    assert reference(a, b, 0.8) == [] and len(mutual_ratio_matches(a, b, 0.8)[0]) == 0
    tied = 0
    for _ in range(20):
        a = rng.integers(0, 4, (60, 3)).astype(np.float32)
        b = rng.integers(0, 4, (50, 3)).astype(np.float32)
        want = reference(a, b, 0.9)
        i, j = mutual_ratio_matches(a, b, 0.9)
        assert list(zip(i.tolist(), j.tolist())) == want
        d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        tied += int(np.count_nonzero((d == d.min(axis=0)).sum(axis=0) > 1))
    assert tied > 100  # the case was there to be got wrong


def test_a_matching_on_more_threads_finds_the_same_features(world, paper):
    """match_threads changes how fast a SIFT matching runs, not what it finds, and gives
    the process its OpenCV thread count back."""
    cam, _, rend = world
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        one = PanoramicTracker(cam, rend.render(paper.goal))
        two = PanoramicTracker(cam, rend.render(paper.goal), match_threads=2)
        assert cv2.getNumThreads() == 1
        np.testing.assert_array_equal(one.desired_kp, two.desired_kp)
        img = rend.render(paper.start)
        a, b = one.step(img), two.step(img)
        assert a.n >= 40 and cv2.getNumThreads() == 1
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.current_px, b.current_px)
    finally:
        cv2.setNumThreads(before)
    with pytest.raises(ValueError, match="match_threads must be >= 0"):
        PanoramicTracker(cam, rend.render(paper.goal), match_threads=-1)


@pytest.mark.parametrize("seed", range(6))
def test_spread_pick_fills_the_emptiest_sectors_first(seed):
    """Water filling: at most ``room`` distinct candidates, and no pick could move to a
    sector that ends with fewer pairs and still has candidates left (checked against the
    final counts, not the function's own levels); in a sector, candidates in order."""
    from episervo.tracking.spread import spread_pick

    rng = np.random.default_rng(seed)
    nb, n = 12, int(rng.integers(1, 80))
    bins = rng.integers(0, nb, n)
    taken = rng.integers(0, 6, nb)
    room = int(rng.integers(0, n + 3))
    pick = spread_pick(bins, taken, room)
    assert len(pick) == min(room, n) and len(set(pick.tolist())) == len(pick)
    picked = np.bincount(bins[pick], minlength=nb)
    left = np.bincount(bins, minlength=nb) - picked
    final = taken + picked
    for a in np.flatnonzero(picked):
        for b in np.flatnonzero(left):
            assert final[a] - 1 <= final[b], (a, b, final)
    for s in range(nb):  # within a sector the first candidates win
        mine = np.flatnonzero(bins == s)
        assert set(pick.tolist()) & set(mine.tolist()) == set(mine[: picked[s]].tolist())


def test_tracker_caps_its_pairs_and_spreads_them_over_the_view(world, paper):
    """max_pairs: a matching adds only as many pairs as fit, spread around the mirror like
    the uncapped set; tracked pairs are never dropped for the cap, only not added."""
    from episervo.tracking import TrackerConfig

    cam, _, rend = world
    img = rend.render(paper.start)
    free = PanoramicTracker(cam, rend.render(paper.goal), TrackerConfig(max_pairs=0))
    # a refresh on every frame: a matching each frame, whose new pairs the cap must bite
    cfg = TrackerConfig(max_pairs=80, refresh_every=1)
    capped = PanoramicTracker(cam, rend.render(paper.goal), cfg)
    everything, m = free.step(img), capped.step(img)
    assert everything.n > 150 and m.n == 80 and m.counts["capped"] > 0

    def sectors(px):
        az = np.arctan2(px[:, 1] - cam.cy, px[:, 0] - cam.cx)
        return set(np.floor((az + np.pi) / (2 * np.pi) * 12).astype(int).tolist())

    assert sectors(m.current_px) == sectors(everything.current_px)
    pose, bit = np.array(paper.start), 0
    for _ in range(5):
        pose = pose + np.array([-0.01, -0.01, 0.0])
        before = set(capped.tracks.ids.tolist())
        m = capped.step(rend.render(tuple(pose)))
        assert m.n <= 80
        if "capped" in m.counts:  # the cap bit this frame's new pairs only
            bit += 1
            lost_otherwise = m.counts["dropped_lk"] + m.counts["dropped_geometry"]
            assert len(before - set(m.ids.tolist())) <= lost_otherwise
    assert bit >= 3


def test_the_tracker_service_takes_the_cap_from_its_command_line():
    from episervo_services.tracker import parser, tracker_config

    assert tracker_config(parser().parse_args(["--max-pairs", "120"]).max_pairs).max_pairs == 120
    assert parser().parse_args([]).max_pairs == 250 and tracker_config(0).max_pairs == 0
    with pytest.raises(ValueError, match="--max-pairs must be >= 0"):
        tracker_config(-1)
    # below the re-matching threshold the tracker would match again forever
    with pytest.raises(ValueError, match="at least replenish_below"):
        tracker_config(10)


def test_the_tracker_service_takes_its_matching_threads_from_its_command_line():
    from episervo_services.tracker import match_threads, parser

    assert parser().parse_args(["--match-threads", "2"]).match_threads == 2
    assert parser().parse_args([]).match_threads == 0
    with pytest.raises(ValueError, match="--match-threads must be >= 0"):
        match_threads(-1)


@pytest.mark.parametrize("tries_left", [3, 0])
def test_the_cap_keeps_room_for_the_features_a_sudden_loss_hid(world, paper, tries_left):
    """During a recovery (its last try too, when no tries are left): the lost features
    matched again come back first, features found elsewhere get only the room the still
    hidden ones do not keep, and no tracked pair is dropped."""
    from episervo.tracking import TrackerConfig, Tracks
    from episervo.tracking.redetection import Redetection
    from episervo.tracking.spread import spread_keep

    cam = world[0]
    cfg = TrackerConfig(max_pairs=100)
    n_old, n_new = 60, 80
    ids = np.arange(n_old + n_new)
    rng = np.random.default_rng(0)
    az = rng.uniform(-np.pi, np.pi, len(ids))
    px = np.column_stack([cam.cx + 200 * np.cos(az), cam.cy + 200 * np.sin(az)])
    added = ids >= n_old
    tracks = Tracks(ids, px, np.ones(len(ids)), added)
    lost_ids = np.arange(n_old, n_old + 30)  # 30 lost: 20 matched again, 10 still hidden
    lost_ids[20:] += 1000
    rd = Redetection(cfg)
    rd.lost_ids, rd.lost_tries = lost_ids, tries_left
    assert rd.recovering("tracks_lost") and rd.recovering("") == (tries_left > 0)
    keep = spread_keep(tracks, cam, cfg, lost_ids, recovering=True)
    assert keep[~added].all()  # tracked pairs stay
    assert keep[n_old : n_old + 20].all()  # the lost ones matched again: all back
    # the rest: 100 - 60 - 20 = 20 of room, 10 of it kept for the hidden ones
    assert np.count_nonzero(keep[n_old + 20 :]) == 10
    # not recovering: the others take the whole room
    free = spread_keep(tracks, cam, cfg, lost_ids, recovering=False)
    assert free[~added].all() and np.count_nonzero(free) == 100


def test_tracking_keeps_pairs_precise_over_motion(world, tracker, paper):
    cam, _, rend = world
    tracker.reset()
    pose = np.array([6.0, -3.0, 0.4])
    for k in range(15):
        m = tracker.step(rend.render(tuple(pose)))
        pose = pose + np.array([-0.03, 0.015, -0.01])  # about 1 m/s, 0.3 rad/s at 30 Hz
    assert m.status is TrackerStatus.OK
    W = rend.world_points(paper.goal, m.desired_px)
    err = np.linalg.norm(
        cam.project(world_to_mirror(W, tuple(pose - np.array([-0.03, 0.015, -0.01])), rend.height))
        - m.current_px,
        axis=1,
    )
    # a few tracks drift along their epipolar curve (T-junctions where wall texture meets the
    # floor move with the viewpoint): measured 93-94 % within 2 px after 15 frames
    assert np.mean(err < 2.0) >= 0.9 and np.median(err) < 0.8


def _truth(rend, cam, goal, pose, desired_px):
    """Where the world points seen at ``desired_px`` from the goal appear from ``pose``."""
    W = rend.world_points(goal, desired_px)
    return cam.project(world_to_mirror(W, tuple(pose), rend.height))


def _occluded(img, cam, frac=0.2, az_deg=30.0):
    """The image with a dark sector covering ``frac`` of the ring (a person close by)."""
    out = img.copy()
    half = 180.0 * frac
    centre = (int(round(cam.cx)), int(round(cam.cy)))
    cv2.ellipse(out, centre, (700, 700), 0, az_deg - half, az_deg + half, 20, -1)
    return out


def _in_sector(px, cam, frac=0.2, az_deg=30.0):
    """(N,) True for pixels inside the sector that ``_occluded`` darkens."""
    az = np.degrees(np.arctan2(px[:, 1] - cam.cy, px[:, 0] - cam.cx))
    return np.abs((az - az_deg + 180.0) % 360.0 - 180.0) < 180.0 * frac


def _occlusion_run(rend, cam, paper, cfg, occlude: bool):
    """45 frames moving at about 0.3 m/s; frames 10-29 with a fifth of the view hidden when
    ``occlude``. Returns the pairs inside that fifth per frame, the last Matches and the
    share of its pairs within 2 px of the ground truth."""
    trk = PanoramicTracker(cam, rend.render(paper.goal), cfg)
    pose = np.array([6.0, -3.0, 0.4])
    step = np.array([-0.01, 0.005, -0.003])
    there = []
    for k in range(45):
        img = rend.render(tuple(pose))
        m = trk.step(_occluded(img, cam) if occlude and 10 <= k < 30 else img)
        there.append(int(_in_sector(m.current_px, cam).sum()))
        last, pose = pose, pose + step
    err = np.linalg.norm(_truth(rend, cam, paper.goal, last, m.desired_px) - m.current_px, axis=1)
    return there, m, float(np.mean(err < 2.0))


@pytest.mark.parametrize("redetect", [True, False])
def test_tracker_redetects_features_after_an_occlusion(world, paper, redetect):
    """A fifth of the view hidden for 20 frames: the tracks there are lost; once it clears,
    re-detection finds features there again within 15 frames (without it that part of the
    view stays empty), and what it finds is as true as the pairs of the same run with no
    occlusion."""
    cam, _, rend = world
    from episervo.tracking import TrackerConfig

    cfg = TrackerConfig() if redetect else TrackerConfig(redetect_tries=0, refresh_every=0)
    there, m, good = _occlusion_run(rend, cam, paper, cfg, occlude=True)
    before, hidden, after = there[9], min(there[10:30]), there[44]
    assert before > 50 and hidden < 0.1 * before, there  # the occlusion took them away
    if redetect:
        assert after >= 0.7 * before, there
        # frame-to-frame tracks drift (the refresh, every 90 frames, corrects that): the
        # re-detected pairs must not make it worse than the same frames without occlusion
        _, _, good_clear = _occlusion_run(rend, cam, paper, cfg, occlude=False)
        assert good >= good_clear - 0.03, (good, good_clear)
    else:
        assert after < 0.3 * before, there


def test_tracker_moves_drifted_tracks_back_onto_their_features(world, paper):
    """Tracks pushed 3 px off their features (what frame-to-frame tracking accumulates) are
    found again by the refresh against the desired image: afterwards every pair is within
    1 px of the ground truth, and the corrections were counted."""
    cam, _, rend = world
    from episervo.tracking import TrackerConfig

    trk = PanoramicTracker(cam, rend.render(paper.goal), TrackerConfig(refresh_every=5))
    pose = np.array([6.0, -3.0, 0.4])
    step = np.array([-0.01, 0.005, -0.003])
    trk.step(rend.render(tuple(pose)))
    trk.tracks.px[::3] += np.array([3.0, 0.0])  # a third of the tracks drifted
    corrected = 0
    for _ in range(6):
        pose = pose + step
        m = trk.step(rend.render(tuple(pose)))
        corrected += m.counts.get("drift_corrected", 0)
    assert corrected > 0
    err = np.linalg.norm(_truth(rend, cam, paper.goal, pose, m.desired_px) - m.current_px, axis=1)
    assert np.mean(err < 1.0) >= 0.95, np.sort(err)[-10:]


@pytest.mark.parametrize(
    "frame,why",
    [
        (np.zeros((640, 640), np.uint8), "verified pairs"),  # covered lens
        (np.full((640, 640), 128, np.uint8), "verified pairs"),  # uniform
        (np.zeros((480, 640), np.uint8), "expected a 640x640"),  # wrong size
        (np.zeros((640, 640), np.float32), "uint8"),  # wrong type
        ("not an image", "numpy image"),
    ],
)
def test_bad_frames_give_lost_without_raising(tracker, frame, why):
    tracker.reset()
    m = tracker.step(frame)
    assert m.status is TrackerStatus.LOST and why in m.reason and m.n < 8


def test_few_features_degrade(world, paper):
    cam, _, rend = world
    img = rend.render(paper.goal)
    trk = PanoramicTracker(cam, img)
    sparse = np.full_like(img, 120)
    keep = np.zeros(img.shape, bool)
    keep[300:340, 520:600] = True  # one small window of texture
    sparse[keep] = img[keep]
    m = trk.step(sparse)
    assert m.status in (TrackerStatus.DEGRADED, TrackerStatus.LOST) and m.n < 60


def test_lost_tracker_fails_the_controller_with_a_reason(world, tracker, paper):
    cam, _, rend = world
    tracker.reset()
    ctrl = EpipolarController(cam, ControllerConfig(starvation_frames=2))
    m = tracker.step(rend.render(paper.start))
    ctrl.step(m.desired_px, m.current_px, 1 / 30)
    for _ in range(10):
        m = tracker.step(np.zeros((640, 640), np.uint8))  # the lens is covered
        ctrl.step(m.desired_px, m.current_px, 1 / 30)
    assert ctrl.phase is Phase.FAILED and "usable pairs" in ctrl.state.reason


def test_closed_loop_through_rendered_images(paper_rendered_metrics):
    m = paper_rendered_metrics
    assert m["converged"], m["reason"]
    assert m["position_error_m"] <= 0.05 and abs(m["heading_error_deg"]) <= 0.5
    assert m["features"] == "rendered" and m["tracker_status_frames"].get("OK", 0) > 0


@pytest.mark.parametrize("start", [(1.74, 8.01, 2.24), (-7.0, 8.26, -0.25)])
def test_initial_matching_far_from_the_goal_in_the_warehouse(start):
    """Starts 9-13 m from the goal and 2 m from a wall, where 800 features gave no verified
    pair at all (the sweep's three FAILED runs): the denser initial set finds the motion."""
    wh = load_scenario("warehouse")
    cam = wh.camera.build(wh.base_dir)
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(wh.world)), wh.camera.height)
    trk = PanoramicTracker(cam, rend.render(wh.goal))
    s = score_initial_match(rend, trk, wh.goal, start)
    assert s.n_pairs >= 8 and s.within_2px >= 0.9, s


def test_a_scenario_builds_its_calibration_file_from_any_directory(tmp_path, monkeypatch):
    """A calibration named relative to the scenario file is found from another directory."""
    monkeypatch.chdir(tmp_path)
    sc = load_scenario("paper-distorted")
    assert Path(sc.camera.calibration).is_absolute() and Path(sc.camera.calibration).is_file()
    assert sc.camera.build().k1 == pytest.approx(-0.2)


@pytest.mark.slow
def test_closed_loop_through_a_distorted_camera_from_an_opencv_calibration():
    """The paper's loop rendered through the unified camera of an OpenCV omnidir file (k1
    -0.2, p1 0.001, skew), from the tests' nearer start (every phase, in half the frames of
    the paper's start; the paper's own start is the golden rendered run above): within 1 cm
    and 0.1 deg, and the world point seen at a pixel lands back on that pixel through the
    distortion."""
    from episervo.camera import UnifiedCamera
    from episervo_sim.runner import run_scenario

    sc = load_scenario("paper-distorted")
    cam = sc.camera.build(sc.base_dir)
    assert isinstance(cam, UnifiedCamera) and cam.k1 == -0.2 and cam.skew == 0.2
    rend = CatadioptricRenderer(cam, build_scene(hall_scene(sc.world)), sc.camera.height)
    px = np.array([[100.5, 320.0], [320.0, 40.25], [500.0, 500.0]])
    P = rend.world_points(sc.start, px)
    back = cam.project(world_to_mirror(P, sc.start, sc.camera.height))
    np.testing.assert_allclose(back, px, atol=1e-6)
    near = dataclasses.replace(sc, start=(2.0, 1.5, math.radians(20.0)))  # NEAR_START
    m = run_scenario(near.with_run(features="rendered")).metrics
    assert m["converged"] and m["verdict"] == "DONE", m["reason"]
    assert m["position_error_m"] <= 0.01 and abs(m["heading_error_deg"]) <= 0.1, m


def test_a_still_view_keeps_its_pairs(world, paper):
    """The same image bit for bit (a still robot, a noise-free camera: a key image taught
    where the robot stands) keeps its pairs: every planar essential matrix explains a view
    that has not moved, where the minimal solver finds none."""
    cam, _, rend = world
    img = rend.render((2.0, 1.5, 0.0))
    trk = PanoramicTracker(cam, img)
    for _ in range(3):
        m = trk.step(img)
        assert m.status is TrackerStatus.OK and m.n >= 100, (m.n, m.reason)
        assert np.abs(m.current_px - m.desired_px).max() < 1e-6
    m = trk.step(rend.render((2.02, 1.5, 0.01)))  # and then it moves
    assert m.status is TrackerStatus.OK and m.n >= 100
