"""c_runtime/nh_obstacles.h, the obstacle geometry of the collision rows, against shapely:
compiled with the real gcc (-Wall -Wextra -Werror -pedantic) into a shared library
(tests/c/obstacles_driver.c, non-static wrappers) and called through cffi.

Random simple polygons (convex, star-shaped, untangled random ones, a few hand-made ones
with straight vertices, combs and spirals; up to 16 vertices, either orientation, also
1e10 m from the site's origin): the stored polygon is the given one counter-clockwise, the
pieces are convex, cover the polygon exactly once (areas to 1e-9) and lie in their
circles; the separation of a body (a rectangle at two poses, points, segments, clouds)
from a piece is shapely's distance when disjoint and the separating-axis value (computed
here from the edge normals) when not, with a line that has the piece on its side;
nh_obs_nearest is the brute-force order, nh_obs_overlap shapely's answer; each validation
error comes with its code and obstacle, and leaves the previous set as it was."""
from __future__ import annotations

import math
import random
import shutil
import subprocess
from pathlib import Path

import cffi
import numpy as np
import pytest
import shapely
from shapely.geometry import LinearRing, LineString, MultiPoint, Point, Polygon

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ROOT / "tests" / "c" / "obstacles_driver.c"
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic",
          f"-I{ROOT / 'c_runtime'}"]

FAST = ("test_header_builds_warning_free", "test_decomposition_of_random_polygons",
        "test_separation_against_shapely", "test_nearest_is_the_brute_force_order",
        "test_nearest_ties_lower_index_first",
        "test_overlap_against_shapely", "test_validation_errors_keep_the_previous_set",
        "test_far_site_frame", "test_frame_rebase_is_the_same_as_a_fresh_set",
        "test_small_limits", "test_degenerate_bodies", "test_same_bits_at_O0_and_O3")

# the API's error codes (the order the brief gives them)
OK, TOO_MANY, FEW, MANY, NOT_FINITE, SELF, DEGENERATE, NULL = range(8)

CDEF = """
size_t obs_size(void);
int obs_max(void); int obs_max_v(void); int obs_max_a(void);
int obs_set(void *o, int n, const int *nv, const double *xy, double ox, double oy, int *bad);
void obs_frame(void *o, double ox, double oy);
int obs_n(const void *o);
int obs_npieces(const void *o);
int obs_polygon(const void *o, int j, double *raw, double *w);
int obs_piece(const void *o, int p, int *owner, int *vi, double *xy, double *circle);
void obs_circle(const void *o, int j, double *circle);
double obs_separation(const void *o, int piece, const double *a, int na, double *nrm, double *c);
int obs_nearest(const void *o, const double *a, int na, int k, int *idx, double *nrm,
                double *c, double *dist);
int obs_overlap(const void *o, const double *a, int na, double margin);
double obs_min_distance(const void *o, const double *a, int na, int *piece);
int obs_hull(const double *a, int na, double *xy);
void obs_counts(long *out);
"""


def build(out: Path, name: str, extra=(), cc="gcc", opt="-O2") -> Path:
    so = out / f"{name}.so"
    flags = [f if f != "-O2" else opt for f in CFLAGS]
    r = subprocess.run([cc, *flags, *extra, "-shared", "-fPIC", str(DRIVER), "-o", str(so),
                        "-lm"], capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return so


class Obs:
    """One nh_obstacles in cffi memory, with the driver's calls in Python terms."""

    def __init__(self, ffi, lib):
        self.ffi, self.lib = ffi, lib
        self.mem = ffi.new("char[]", lib.obs_size())    # zeroed: the empty set
        self.max_v = lib.obs_max_v()

    def set(self, polys, ox=0.0, oy=0.0):
        ffi = self.ffi
        nv = [len(p) for p in polys]
        xy = [c for p in polys for v in p for c in v]
        bad = ffi.new("int *", 12345)
        code = self.lib.obs_set(self.mem, len(polys), ffi.new("int[]", nv or [0]),
                                ffi.new("double[]", xy or [0.0]), ox, oy, bad)
        return code, bad[0]

    def set_raw(self, n, nv, xy, ox=0.0, oy=0.0):
        bad = self.ffi.new("int *", 12345)
        nvp = self.ffi.NULL if nv is None else self.ffi.new("int[]", nv)
        xyp = self.ffi.NULL if xy is None else self.ffi.new("double[]", xy)
        return self.lib.obs_set(self.mem, n, nvp, xyp, ox, oy, bad), bad[0]

    def frame(self, ox, oy):
        self.lib.obs_frame(self.mem, ox, oy)

    def polygon(self, j):
        raw = self.ffi.new("double[]", 2 * self.max_v)
        w = self.ffi.new("double[]", 2 * self.max_v)
        n = self.lib.obs_polygon(self.mem, j, raw, w)
        return ([(raw[2 * k], raw[2 * k + 1]) for k in range(n)],
                [(w[2 * k], w[2 * k + 1]) for k in range(n)])

    def pieces(self):
        ffi, out = self.ffi, []
        owner, vi = ffi.new("int *"), ffi.new("int[]", self.max_v)
        xy, circ = ffi.new("double[]", 2 * self.max_v), ffi.new("double[3]")
        for p in range(self.lib.obs_npieces(self.mem)):
            n = self.lib.obs_piece(self.mem, p, owner, vi, xy, circ)
            out.append((owner[0], [vi[k] for k in range(n)],
                        [(xy[2 * k], xy[2 * k + 1]) for k in range(n)], tuple(circ)))
        return out

    def state(self):
        """Everything stored (to see that a failed set left it as it was)."""
        return (bytes(self.ffi.buffer(self.mem)),)

    def separation(self, piece, a):
        ffi = self.ffi
        nrm, c = ffi.new("double[2]"), ffi.new("double *")
        s = self.lib.obs_separation(self.mem, piece, ffi.new("double[]", flat(a)), len(a),
                                    nrm, c)
        return s, (nrm[0], nrm[1]), c[0]

    def nearest(self, a, k):
        ffi = self.ffi
        idx, nrm = ffi.new("int[]", max(k, 1)), ffi.new("double[]", 2 * max(k, 1))
        c, dist = ffi.new("double[]", max(k, 1)), ffi.new("double[]", max(k, 1))
        r = self.lib.obs_nearest(self.mem, ffi.new("double[]", flat(a)), len(a), k, idx, nrm,
                                 c, dist)
        return [(idx[i], dist[i], (nrm[2 * i], nrm[2 * i + 1]), c[i]) for i in range(max(r, 0))], r

    def overlap(self, a, margin):
        return self.lib.obs_overlap(self.mem, self.ffi.new("double[]", flat(a)), len(a), margin)

    def min_distance(self, a):
        piece = self.ffi.new("int *")
        d = self.lib.obs_min_distance(self.mem, self.ffi.new("double[]", flat(a)), len(a), piece)
        return d, piece[0]

    def counts(self):
        out = self.ffi.new("long[4]")
        self.lib.obs_counts(out)
        return list(out)


def flat(a):
    return [c for v in a for c in v] or [0.0]


# ---- polygons ------------------------------------------------------------------------------
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _proper_cross(p, q, r, s):
    return (_cross(r, s, p) * _cross(r, s, q) < 0) and (_cross(p, q, r) * _cross(p, q, s) < 0)


def well_simple(pts, tol) -> bool:
    """Simple, and non-adjacent edges at least tol apart (no near-touching: the C code's
    exact tests and shapely's would then be asked the same well-posed question)."""
    ring = LinearRing(pts)
    if not ring.is_simple or not Polygon(pts).is_valid:
        return False
    n = len(pts)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if LineString([pts[i], pts[i + 1]]).distance(
                    LineString([pts[j], pts[(j + 1) % n]])) < tol:
                return False
    return abs(Polygon(pts).area) > tol * tol


def star(rng, n, R, convex=False):
    while True:
        ang = sorted(rng.uniform(0, 2 * math.pi) for _ in range(n))
        if min((ang[(i + 1) % n] - ang[i]) % (2 * math.pi) for i in range(n)) > 0.05:
            break
    rad = [R if convex else rng.uniform(0.25, 1.0) * R for _ in range(n)]
    return [(r * math.cos(t), r * math.sin(t)) for r, t in zip(rad, ang)]


def untangled(rng, n, R):
    """A random simple polygon: random points, crossings removed by 2-opt reversals."""
    pts = [(rng.uniform(-R, R), rng.uniform(-R, R)) for _ in range(n)]
    for _ in range(10000):
        for i in range(n):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue
                if _proper_cross(pts[i], pts[i + 1], pts[j], pts[(j + 1) % n]):
                    pts[i + 1:j + 1] = pts[i + 1:j + 1][::-1]
                    break
            else:
                continue
            break
        else:
            return pts
    raise AssertionError("2-opt did not finish")


def comb(teeth, w=1.0, h=3.0):
    pts = [(0.0, 0.0), (teeth * 2 * w - w, 0.0)]
    for t in range(teeth - 1, -1, -1):
        x = 2 * w * t
        pts += [(x + w, h), (x, h)]
        if t:
            pts += [(x, 1.0), (x - w, 1.0)]
    return pts


HAND = {
    "square_midpoints": [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1)],
    "L": [(0, 0), (3, 0), (3, 1), (1, 1), (1, 3), (0, 3)],
    "comb4": comb(4),
    "spiral": [(0, 0), (6, 0), (6, 6), (1, 6), (1, 2), (4, 2), (4, 4), (3, 4), (3, 3), (2, 3),
               (2, 5), (5, 5), (5, 1), (0, 1)],
    "sliver": [(0, 0), (10, 0), (10, 1e-3)],
    "arrow": [(0, 0), (4, 2), (0, 4), (1, 2)],
}


def random_polygons(rng, count, max_v=16, spread=40.0):
    out = []
    while len(out) < count:
        kind = rng.choice(("convex", "star", "random", "random"))
        n = rng.randint(3, max_v)
        R = rng.uniform(0.5, 6.0)
        pts = star(rng, n, R, convex=kind == "convex") if kind != "random" else untangled(rng, n, R)
        if not well_simple(pts, 1e-4 * R):
            continue
        dx, dy = rng.uniform(-spread, spread), rng.uniform(-spread, spread)
        pts = [(x + dx, y + dy) for x, y in pts]
        if rng.random() < 0.5:
            pts = pts[::-1]
        k = rng.randrange(len(pts))
        out.append(pts[k:] + pts[:k])
    return out


def body(rng, cx, cy, kind=None):
    """Query points: a 4.5 x 2 rectangle at two poses, a point, a segment, or a cloud."""
    kind = kind or rng.choice(("two_poses", "two_poses", "rect", "point", "segment", "cloud"))
    if kind in ("two_poses", "rect"):
        out = []
        th = rng.uniform(-math.pi, math.pi)
        for pose in range(2 if kind == "two_poses" else 1):
            t = th + pose * rng.uniform(-0.3, 0.3)
            px, py = cx + pose * 0.8 * math.cos(t), cy + pose * 0.8 * math.sin(t)
            for lx, ly in ((-1.0, -1.0), (3.5, -1.0), (3.5, 1.0), (-1.0, 1.0)):
                out.append((px + lx * math.cos(t) - ly * math.sin(t),
                            py + lx * math.sin(t) + ly * math.cos(t)))
        return out
    if kind == "point":
        return [(cx, cy)]
    if kind == "segment":
        t = rng.uniform(0, math.pi)
        return [(cx, cy), (cx + 3 * math.cos(t), cy + 3 * math.sin(t))]
    return [(cx + rng.gauss(0, 1.5), cy + rng.gauss(0, 1.5)) for _ in range(rng.randint(3, 64))]


def hull_geom(a):
    return MultiPoint(a).convex_hull


def sat_value(hull_pts, piece):
    """max over the edge normals of both of (min over the hull - max over the piece)."""
    h, p = np.array(hull_pts, float), np.array(piece, float)
    axes = []
    for poly, sign in ((p, 1.0), (h, -1.0)):
        if len(poly) < 2:
            continue
        for i in range(len(poly)):
            d = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([d[1], -d[0]]) / np.hypot(*d)      # outward for counter-clockwise
            axes.append(sign * n)
    return max((h @ n).min() - (p @ n).max() for n in axes)


def ccw_area(pts):
    return 0.5 * sum(pts[i][0] * pts[(i + 1) % len(pts)][1] - pts[(i + 1) % len(pts)][0] * pts[i][1]
                     for i in range(len(pts)))


# ---- fixtures ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ffi():
    f = cffi.FFI()
    f.cdef(CDEF)
    return f


@pytest.fixture(scope="module")
def libdir(tmp_path_factory):
    return tmp_path_factory.mktemp("obstacles")


@pytest.fixture(scope="module")
def lib(ffi, libdir):
    return ffi.dlopen(str(build(libdir, "obstacles")))


@pytest.fixture
def obs(ffi, lib):
    return Obs(ffi, lib)


@pytest.fixture(scope="module")
def scene():
    """64 random obstacles (the default NH_OBS_MAX) in a 120 m square."""
    return random_polygons(random.Random(7), 64, spread=60.0)


# ---- tests ---------------------------------------------------------------------------------
def test_header_builds_warning_free(tmp_path):
    """The header alone and the driver, strict C99 at several levels, and for the M7."""
    src = tmp_path / "only.c"
    src.write_text('#include "nh_obstacles.h"\n')
    for opt in ("-O0", "-O3", "-Os"):
        r = subprocess.run(["gcc", opt, *CFLAGS[:1], *CFLAGS[2:], "-c", str(src), "-o",
                            str(tmp_path / "only.o")], capture_output=True, text=True)
        assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    if shutil.which("arm-none-eabi-gcc"):
        for s in (src, DRIVER):
            r = subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m7", "-mthumb", "-O3",
                                "-mfpu=fpv5-d16", "-mfloat-abi=hard", *CFLAGS[:1], *CFLAGS[2:],
                                "-c", str(s), "-o", str(tmp_path / "m7.o")],
                               capture_output=True, text=True)
            assert r.returncode == 0 and not r.stderr.strip(), r.stderr


def check_decomposition(o: Obs, given, ox, oy):
    """The stored polygons are the given ones counter-clockwise; the pieces convex, inside
    their circles, covering each polygon once; working = raw - origin exactly."""
    pieces = o.pieces()
    assert o.lib.obs_n(o.mem) == len(given)
    for j, g in enumerate(given):
        raw, w = o.polygon(j)
        assert ccw_area([(x - raw[0][0], y - raw[0][1]) for x, y in raw]) > 0
        assert raw[0] == tuple(map(float, g[0]))
        assert raw in ([tuple(map(float, v)) for v in g],
                       [tuple(map(float, g[0]))] + [tuple(map(float, v)) for v in g[1:][::-1]])
        assert w == [(x - ox, y - oy) for x, y in raw]
        poly = Polygon(w)
        mine = [p for p in pieces if p[0] == j]
        assert 1 <= len(mine) <= len(g) - 2
        if shapely.is_ccw(LinearRing(w)) and all(_cross(w[k - 1], w[k], w[(k + 1) % len(w)]) > 0
                                                  for k in range(len(w))):
            assert len(mine) == 1                   # a strictly convex polygon is one piece
        scale = max(poly.bounds[2] - poly.bounds[0], poly.bounds[3] - poly.bounds[1])
        for owner, vi, xy, (cx, cy, r) in mine:
            assert len(set(vi)) == len(vi) >= 3
            assert xy == [w[k] for k in vi]
            for k in range(len(xy)):                # counter-clockwise, convex at every vertex
                assert _cross(xy[k - 1], xy[k], xy[(k + 1) % len(xy)]) >= -1e-12 * scale ** 2
            pp = Polygon(xy)
            assert pp.is_valid and pp.area > 0
            assert abs(pp.convex_hull.area - pp.area) <= 1e-9 * pp.area
            assert all(math.hypot(x - cx, y - cy) <= r for x, y in xy)
        areas = [Polygon(p[2]).area for p in mine]
        union = shapely.union_all([Polygon(p[2]) for p in mine])
        assert abs(sum(areas) - poly.area) <= 1e-9 * poly.area      # no overlaps ...
        assert abs(union.area - poly.area) <= 1e-9 * poly.area      # ... and all of it
        assert union.symmetric_difference(poly).area <= 1e-9 * poly.area
        circ = o.ffi.new("double[3]")
        o.lib.obs_circle(o.mem, j, circ)
        assert all(math.hypot(x - circ[0], y - circ[1]) <= circ[2] for x, y in w)


def test_decomposition_of_random_polygons(obs):
    rng = random.Random(1)
    polys = random_polygons(rng, 300) + list(HAND.values())
    polys += [p[::-1] for p in HAND.values()]
    for start in range(0, len(polys), 64):
        chunk = polys[start:start + 64]
        assert obs.set(chunk, 3.0, -2.0) == (OK, -1)
        check_decomposition(obs, chunk, 3.0, -2.0)
    # the comb and the spiral are far from convex: pieces, not triangles only
    assert obs.set([HAND["comb4"], HAND["spiral"]]) == (OK, -1)
    counts = [sum(1 for p in obs.pieces() if p[0] == j) for j in range(2)]
    assert counts[0] < len(HAND["comb4"]) - 2 and counts[1] < len(HAND["spiral"]) - 2


def check_separation(o: Obs, piece, xy, a, tol):
    s, nrm, c = o.separation(piece, a)
    assert abs(math.hypot(*nrm) - 1) < 1e-14
    P, A = np.array(xy), np.array(a)
    assert (P @ nrm).max() <= c + 1e-12 * (1 + abs(c))          # the piece on its side
    assert abs((P @ nrm).max() - c) <= 1e-12 * (1 + abs(c))     # c is its support value
    assert abs((A @ nrm).min() - c - s) <= tol                  # the line has the gap s
    hg, pg = hull_geom(a), Polygon(xy)
    d = hg.distance(pg)
    if d > 0:
        assert s > 0 and abs(s - d) <= tol, (s, d)
    else:
        hull_pts = list(hg.exterior.coords)[:-1] if hg.geom_type == "Polygon" else \
            list(hg.coords) if hg.geom_type == "LineString" else [hg.coords[0]]
        if hg.geom_type == "Polygon" and not shapely.is_ccw(hg.exterior):
            hull_pts = hull_pts[::-1]
        assert s <= tol and abs(s - sat_value(hull_pts, xy)) <= tol, (s, sat_value(hull_pts, xy))
    return s, d


def test_separation_against_shapely(obs):
    rng = random.Random(2)
    polys = random_polygons(rng, 64, spread=20.0)
    assert obs.set(polys, -1.5, 0.5) == (OK, -1)
    pieces = obs.pieces()
    disjoint = overlapping = 0
    for _ in range(1500):
        p = rng.randrange(len(pieces))
        xy = pieces[p][2]
        cx, cy = Polygon(xy).centroid.coords[0]
        a = body(rng, cx + rng.gauss(0, 4), cy + rng.gauss(0, 4))
        s, d = check_separation(obs, p, xy, a, 1e-9)
        disjoint += d > 0
        overlapping += d == 0
    assert disjoint > 300 and overlapping > 300


def test_degenerate_bodies(obs):
    """A point, duplicate points, collinear points, a point on an edge, a body touching."""
    sq = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
    assert obs.set([sq]) == (OK, -1)
    xy = obs.pieces()[0][2]
    cases = {
        "inside point": ([(0.5, 1.0)], -0.5),
        "outside point": ([(5.0, 6.0)], 5.0),
        "diagonal point": ([(-3.0, -4.0)], 5.0),
        "duplicates": ([(3.0, 1.0)] * 5, 1.0),
        "collinear": ([(3.0, 0.0), (3.0, 5.0), (3.0, 2.0), (3.0, -1.0)], 1.0),
        "on edge": ([(1.0, 2.0)], 0.0),
        "touching square": ([(2.0, 0.5), (4.0, 0.5), (4.0, 1.5), (2.0, 1.5)], 0.0),
        "corner to corner": ([(3.0, 3.0), (4.0, 3.0), (4.0, 4.0)], math.sqrt(2.0)),
        "segment through": ([(-1.0, 0.5), (3.0, 0.5)], -0.5),
        "covering": ([(-1.0, -1.0), (3.0, -1.0), (3.0, 3.0), (-1.0, 3.0)], -3.0),
    }
    for name, (a, want) in cases.items():
        s, nrm, c = obs.separation(0, a)
        assert abs(s - want) <= 1e-12, (name, s, want)
        check_separation(obs, 0, xy, a, 1e-12)
    hull = obs.ffi.new("double[]", 128)
    assert obs.lib.obs_hull(obs.ffi.new("double[]", [1.0, 2.0] * 7), 7, hull) == 1
    # invalid calls: NAN, -1, 1 (an overlap: the safe answer)
    assert math.isnan(obs.separation(1, [(0.0, 0.0)])[0])
    assert math.isnan(obs.separation(0, [])[0])
    assert obs.nearest([], 3)[1] == -1 and obs.overlap([], 0.0) == 1
    assert obs.nearest([(0.0, 0.0)] * 65, 3)[1] == -1
    assert obs.nearest([(9.0, 9.0)], 0) == ([], 0)


def brute(o: Obs, a):
    return sorted(((o.separation(p, a)[0], p) for p in range(o.lib.obs_npieces(o.mem))))


def test_nearest_is_the_brute_force_order(obs, scene):
    rng = random.Random(3)
    assert obs.set(scene, 10.0, -5.0) == (OK, -1)
    n = obs.lib.obs_npieces(obs.mem)
    obs.counts()
    tested = []
    for _ in range(150):
        a = body(rng, rng.uniform(-70, 70), rng.uniform(-70, 70))
        ref = brute(obs, a)
        obs.counts()
        for k in (1, 3, 8):
            got, r = obs.nearest(a, k)
            assert r == k and [(d, p) for p, d, _, _ in got] == ref[:k]
            for p, d, nrm, c in got:
                assert (d, nrm, c) == obs.separation(p, a)
            if k == 3:
                tested.append(obs.counts()[2])
            else:
                obs.counts()
        d, p = obs.min_distance(a)
        assert (d, p) == ref[0]
    got, r = obs.nearest([(0.0, 0.0)], n + 5)
    assert r == n and [(d, p) for p, d, _, _ in got] == brute(obs, [(0.0, 0.0)])
    # the circles skip most pieces: K = 3 evaluates a few of the ~hundreds
    assert n > 150 and np.mean(tested) < 0.1 * n, (np.mean(tested), n)


def test_nearest_ties_lower_index_first(obs):
    """Two copies of a square: equal separations, the lower piece index first."""
    sq = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    assert obs.set([sq, sq, [(5.0, 5.0), (6.0, 5.0), (6.0, 6.0)]]) == (OK, -1)
    got, r = obs.nearest([(0.5, 3.0)], 2)
    assert r == 2 and [p for p, *_ in got] == [0, 1] and got[0][1] == got[1][1] == 2.0
    got, r = obs.nearest([(0.5, 3.0)], 1)
    assert [p for p, *_ in got] == [0]
    assert obs.min_distance([(0.5, 3.0)]) == (2.0, 0)


def test_overlap_against_shapely(obs, scene):
    rng = random.Random(4)
    assert obs.set(scene, 0.0, 0.0) == (OK, -1)
    shapes = [Polygon(p) for p in scene]
    hits = misses = 0
    for _ in range(400):
        a = body(rng, rng.uniform(-65, 65), rng.uniform(-65, 65))
        margin = rng.choice((0.0, rng.uniform(0.0, 3.0), -0.2))
        hg = hull_geom(a)
        d = min(hg.distance(s) for s in shapes)
        if margin > 0 or d > 0:
            if abs(d - margin) < 1e-6:
                continue
            want = d < margin
        else:                                   # margin <= 0 and touching: depth decides
            depth = -min(o for o, _ in brute(obs, a))
            if hg.geom_type != "Polygon" or abs(depth + margin) < 1e-6:
                continue
            want = depth > -margin
        assert obs.overlap(a, margin) == want, (a, margin, d)
        hits += want
        misses += not want
    assert hits > 50 and misses > 50
    assert obs.set([]) == (OK, -1) and obs.lib.obs_npieces(obs.mem) == 0
    assert obs.overlap([(0.0, 0.0)], 100.0) == 0
    assert obs.nearest([(0.0, 0.0)], 4) == ([], 0)
    assert obs.min_distance([(0.0, 0.0)]) == (math.inf, -1)


BOWTIE = [(0, 0), (2, 2), (2, 0), (0, 2)]
ERRORS = {
    "two vertices": ([(0, 0), (1, 0)], FEW),
    "no vertices": ([], FEW),
    "seventeen": (star(random.Random(5), 17, 3.0, convex=True), MANY),
    "nan": ([(0, 0), (1, 0), (math.nan, 1)], NOT_FINITE),
    "inf": ([(0, 0), (math.inf, 0), (1, 1)], NOT_FINITE),
    "-inf": ([(0, 0), (1, 0), (1, -math.inf)], NOT_FINITE),
    "too wide": ([(0, 0), (1e200, 0), (0, 1)], NOT_FINITE),
    "bowtie": (BOWTIE, SELF),
    "repeated consecutive": ([(0, 0), (1, 0), (1, 0), (1, 1), (0, 1)], SELF),
    "repeated first-last": ([(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)], SELF),
    "repeated apart": ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 1)], SELF),
    "vertex on an edge": ([(0, 0), (4, 0), (4, 2), (2, 0.0), (0, 2)], SELF),
    "fold back": ([(0, 0), (3, 0), (3, 3), (3, 1), (0, 3)], SELF),
    "spike out": ([(0, 0), (2, 0), (4, 0), (2, 0.0 + 0), (2, 2)], SELF),
    "edges overlapping": ([(0, 0), (4, 0), (4, 1), (1, 1), (1, 0), (0, 1)], SELF),
    "collinear three": ([(0, 0), (1, 1), (3, 3)], DEGENERATE),
    "collinear folded": ([(0, 0), (2, 0), (1, 0)], DEGENERATE),
    "collinear five": ([(0, 0), (1, 2), (2, 4), (3, 6), (-1, -2)], DEGENERATE),
}


def random_tangled(rng):
    while True:
        pts = [(rng.uniform(0, 5), rng.uniform(0, 5)) for _ in range(rng.randint(4, 12))]
        if not LinearRing(pts).is_simple:
            return pts


def test_validation_errors_keep_the_previous_set(obs, scene):
    assert obs.set(scene[:10], 1.0, 2.0) == (OK, -1)
    before = obs.state()
    good = scene[10:14]
    for name, (poly, code) in ERRORS.items():
        for at in (0, 2, 4):
            polys = good[:at] + [poly] + good[at:]
            assert obs.set(polys, 5.0, 5.0) == (code, at), name
            assert obs.state() == before, name
    rng = random.Random(6)
    for _ in range(50):
        assert obs.set(good[:1] + [random_tangled(rng)] + good[1:], 5.0, 5.0) == (SELF, 1)
    max_n = obs.lib.obs_max()
    assert obs.set(scene[:1] * (max_n + 1)) == (TOO_MANY, -1)
    assert obs.set_raw(-1, [3], [0.0] * 6) == (TOO_MANY, -1)
    assert obs.set_raw(1, None, [0.0] * 6) == (NULL, -1)
    assert obs.set_raw(1, [3], None) == (NULL, -1)
    assert obs.set(good, math.nan, 0.0) == (NOT_FINITE, -1)
    assert obs.state() == before
    # the first bad obstacle is the one reported
    assert obs.set(good[:1] + [BOWTIE, [(0, 0), (1, 0)]]) == (SELF, 1)
    # the full count is fine; n = 0 clears
    assert obs.set(scene[:1] * max_n) == (OK, -1) and obs.lib.obs_n(obs.mem) == max_n
    assert obs.set([]) == (OK, -1) and obs.lib.obs_n(obs.mem) == 0
    assert obs.set_raw(0, None, None) == (OK, -1)


def test_far_site_frame(obs):
    """Polygons 1e10 m from the site's origin: validated and decomposed as near it (the
    predicates work relative to a vertex), queried in the working frame near them."""
    rng = random.Random(8)
    T = (1e10, -7e9)
    polys = random_polygons(rng, 64, spread=30.0)
    # a grid of 2^-10 m: exact at 1e10 (ulp 2^-19)
    q = [[(round(x * 1024) / 1024, round(y * 1024) / 1024) for x, y in p] for p in polys]
    q = [p for p in q if well_simple(p, 1e-3)]
    far = [[(x + T[0], y + T[1]) for x, y in p] for p in q]
    ox, oy = T[0] + 0.5, T[1] - 0.25
    assert obs.set(far, ox, oy) == (OK, -1)
    check_decomposition(obs, far, ox, oy)
    for j, p in enumerate(q):                   # the working frame is the small one, shifted
        assert obs.polygon(j)[1][0] == (p[0][0] - 0.5, p[0][1] + 0.25)
    pieces = obs.pieces()
    for _ in range(300):
        p = rng.randrange(len(pieces))
        cx, cy = Polygon(pieces[p][2]).centroid.coords[0]
        check_separation(obs, p, pieces[p][2], body(rng, cx + rng.gauss(0, 4), cy + rng.gauss(0, 4)),
                         1e-9)
    # thin and nearly crossing shapes at 1e10 are told apart
    thin = [(T[0] + x, T[1] + y) for x, y in [(0, 0), (10, 0), (10, 2 ** -12), (0, 2 ** -12)]]
    cross = [(T[0] + x, T[1] + y) for x, y in [(0, 0), (10, 0), (10, 1), (5, -2 ** -12), (0, 1)]]
    touch = [(T[0] + x, T[1] + y) for x, y in [(0, 0), (10, 0), (10, 1), (5, 0), (0, 1)]]
    near = [(T[0] + x, T[1] + y) for x, y in [(0, 0), (10, 0), (10, 1), (5, 2 ** -12), (0, 1)]]
    assert obs.set([thin, near], ox, oy) == (OK, -1)
    assert obs.set([thin, cross], ox, oy) == (SELF, 1)
    assert obs.set([touch, thin], ox, oy) == (SELF, 0)
    col = [(T[0] + x, T[1] + y) for x, y in [(0, 0), (2 ** -10, 2 ** -10), (1, 1)]]
    assert obs.set([col], ox, oy) == (DEGENERATE, 0)


def test_frame_rebase_is_the_same_as_a_fresh_set(ffi, lib, scene):
    """nh_obs_frame to (ox, oy) gives the bits a set made with (ox, oy) gives."""
    T = (3e9, 4e9)
    far = [[(x + T[0], y + T[1]) for x, y in p] for p in scene[:30]]
    a, b = Obs(ffi, lib), Obs(ffi, lib)
    assert a.set(far, 0.0, 0.0) == (OK, -1)
    assert b.set(far, T[0] + 1.0, T[1] - 1.0) == (OK, -1)
    a.frame(T[0] + 1.0, T[1] - 1.0)
    assert a.pieces() == b.pieces()
    rng = random.Random(9)
    for _ in range(50):
        body_ = body(rng, rng.uniform(-60, 60), rng.uniform(-60, 60))
        assert a.nearest(body_, 4) == b.nearest(body_, 4)


def test_small_limits(ffi, libdir):
    """NH_OBS_MAX = 3, NH_OBS_MAX_V = 5 (set by the generated code before the #include)."""
    small = Obs(ffi, ffi.dlopen(str(build(libdir, "small", ["-DNH_OBS_MAX=3",
                                                            "-DNH_OBS_MAX_V=5"]))))
    assert small.lib.obs_max() == 3 and small.lib.obs_max_v() == 5
    pent = [(0, 0), (2, 0), (2, 2), (1, 1), (0, 2)]
    hexa = pent + [(-1, 1)]
    assert small.set([pent] * 3) == (OK, -1)
    assert small.lib.obs_npieces(small.mem) == 6          # 3 (5 - 2): the macro's bound
    assert small.set([pent] * 4) == (TOO_MANY, -1)
    assert small.set([pent, hexa]) == (MANY, 1)
    check_decomposition(small, [pent] * 3, 0.0, 0.0)


def test_same_bits_at_O0_and_O3(ffi, libdir, scene):
    libs = [ffi.dlopen(str(build(libdir, f"obs{opt}", opt=opt))) for opt in ("-O0", "-O3")]
    os_ = [Obs(ffi, lb) for lb in libs]
    for o in os_:
        assert o.set(scene, 2.0, 3.0) == (OK, -1)
    assert os_[0].state() == os_[1].state()
    rng = random.Random(10)
    for _ in range(40):
        a = body(rng, rng.uniform(-60, 60), rng.uniform(-60, 60))
        assert os_[0].nearest(a, 5) == os_[1].nearest(a, 5)
