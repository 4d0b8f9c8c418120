"""Small meshes and a float64 brute-force ray/triangle intersector for the tests."""
import numpy as np


def icosphere(level=2, radius=1.0):
    """A sphere of 20 * 4**level triangles (vertices (V, 3) float32, faces (F, 3) int64)."""
    t = (1.0 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(level):
        cache = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return (np.array(verts) * radius).astype(np.float32), np.array(f, dtype=np.int64)


def triangle_soup(count, seed=1, size=0.3):
    """count random triangles in [-1, 1]^3, edges up to about `size` long."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-1, 1, (count, 1, 3))
    verts = (centres + rng.uniform(-size, size, (count, 3, 3))).reshape(-1, 3)
    return verts.astype(np.float32), np.arange(3 * count, dtype=np.int64).reshape(-1, 3)


def random_rays(n, seed=2, radius=3.0):
    """Rays from a sphere of `radius` (and a few from inside the unit cube) towards random
    points of [-1, 1]^3; directions not normalised."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= radius / np.linalg.norm(o, axis=1, keepdims=True)
    inside = rng.random(n) < 0.2
    o[inside] = rng.uniform(-1, 1, (inside.sum(), 3))
    target = rng.uniform(-1, 1, (n, 3))
    d = (target - o) * rng.uniform(0.5, 2.0, (n, 1))
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def brute_force(origins, directions, vertices, faces, tnear=0.0, tfar=np.inf, slack=0.0):
    """Moeller-Trumbore in float64 over every triangle. Returns (t, prim, u, v, tri_t) with t =
    inf / prim = -1 on a miss, and tri_t the (N, F) matrix of each triangle's hit distance (inf
    where it misses). slack > 0 enlarges each triangle's barycentric bounds (< 0 shrinks)."""
    o = origins.astype(np.float64)[:, None, :]
    d = directions.astype(np.float64)[:, None, :]
    v = vertices.astype(np.float64)
    v0, v1, v2 = v[faces[:, 0]][None], v[faces[:, 1]][None], v[faces[:, 2]][None]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(d, e2)
    det = np.sum(e1 * p, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - v0
        u = np.sum(s * p, axis=2) * inv
        q = np.cross(s, e1)
        vv = np.sum(d * q, axis=2) * inv
        t = np.sum(e2 * q, axis=2) * inv
    ok = ((np.abs(det) > 1e-300) & (u >= -slack) & (vv >= -slack) & (u + vv <= 1 + slack)
          & (t >= tnear) & (t <= tfar))
    tri_t = np.where(ok, t, np.inf)
    prim = np.argmin(tri_t, axis=1)
    rows = np.arange(len(prim))
    best = tri_t[rows, prim]
    hit = np.isfinite(best)
    return (best, np.where(hit, prim, -1), np.where(hit, u[rows, prim], 0),
            np.where(hit, vv[rows, prim], 0), tri_t)
