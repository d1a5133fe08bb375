#!/usr/bin/env python3
"""The peer: the view-attribute pipeline a graphics researcher would write in Python instead of
thumbgal (issue 24, part 4). Not part of the test suite; see benches/peer/README.md.

    peer.py export GALLERY_DIR RULES.cga MODELS_DIR [--thumbgal BIN]
        one .glb per sample of a `thumbgal gallery` run (its samples.csv: start shape and
        parameters; seed of sample i = splitmix64(seed ^ i), as thumbgal samples), written by
        `thumbgal derive`, and MODELS_DIR/manifest.json with the gallery's best view.
    peer.py measure MODELS_DIR [--res 256] [--measures spec|all] [--json] [--vectors FILE.csv]
        trimesh loads each model, VTK renders it off-screen from the manifest's view with one flat
        ID colour per face (no lighting, no anti-aliasing), the image comes back to numpy and
        numpy computes the view attributes. Times load and analysis separately.
    peer.py check MODELS_DIR [--thumbgal BIN] [--count 8] [--peer-vectors V.csv [--against S.csv]]
        the peer's vectors against `thumbgal attrs FILE.glb --view AZ,EL --json` (cluster
        variant) on a few models; with the vectors of a measure run, every model against the
        rule-set gallery's samples.csv and (--against) a samples.csv of thumbgal run on the
        same .glb files.
    peer.py summary RESULTS_DIR
        the table of a `benches/peer/run` results folder.

Measures (SPEC.md section 6, the cluster variant: a5', a6'): all eight, from the face-ID image:
a1 pixels, a2 visible surface, a3 silhouette, a4 luminance contrast (SPEC's three camera-fixed
lights, evaluated per face in numpy since flat shading under directional lights is constant over
a face), a5' normal ratio, a6' form, a7 terminal types, a8 terminal entropy (solid-angle
weighted). `--measures all` adds three classic viewpoint measures thumbgal does not compute:
the visible-face ratio, viewpoint entropy (Vazquez et al. 2001: the faces' projected solid
angles, the background as face 0, in bits) and depth variation (std of eye-space depth over
object pixels / the bounding sphere's diameter, from the read-back depth buffer).
"""

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy as np  # noqa: E402

FOV_Y_DEG = 30.0
LIGHTS = [((-0.5, 0.6, 0.6), 0.8), ((0.8, 0.2, 0.6), 0.35), ((0.0, 0.5, -1.0), 0.5)]
AMBIENT = 0.1
MIN_FACE_AREA = 1e-9
SPEC_NAMES = ["a1", "a2", "a3", "a4", "a5", "a6", "a7", "a8"]
EXTRA_NAMES = ["visible_face_ratio", "viewpoint_entropy_bits", "depth_variation"]


def splitmix64(x):
    m = (1 << 64) - 1
    z = (x + 0x9E3779B97F4A7C15) & m
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & m
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & m
    return z ^ (z >> 31)


# ---------------------------------------------------------------------------------------------
# export


def export(args):
    gallery = Path(args.gallery)
    record = json.loads((gallery / "gallery.json").read_text())
    names = record["param_names"]
    seed = int(record["seed"])
    out = Path(args.models)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    with open(gallery / "samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    t0 = time.perf_counter()
    for row in rows:
        i = int(row["index"])
        cmd = [args.thumbgal, "derive", args.rules, "--start", row["start_shape"], "--seed", str(splitmix64(seed ^ i))]
        for name in names:
            value = row[name]
            if value[:1] == "'" and value[1:2] in ("=", "+", "-", "@", "\t", "\r"):
                value = value[1:]  # samples.csv's spreadsheet guard
            cmd.append(f"--param={name}={value}")
        name = f"s{i:05d}.glb"
        cmd += ["-o", str(out / name)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        files.append(name)
    manifest = {
        "rules": args.rules,
        "gallery": str(gallery),
        "seed": seed,
        "view": {"azimuth": record["best_view"]["azimuth"], "elevation": record["best_view"]["elevation"]},
        "resolution": record["resolution"],
        "models": files,
        "thumbgal_vectors": {f: [float(r[a]) for a in SPEC_NAMES] for f, r in zip(files, rows)},
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    print(f"exported {len(files)} models to {out} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# loading (the "models prebuilt" part: excluded from the analysis time, reported on its own)


def linear_to_srgb(c):
    c = np.clip(c, 0.0, 1.0)
    return np.clip(np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055), 0.0, 1.0)


def load_model(path):
    """Triangles (T×3×3 float64, world), terminal id and sRGB colour per triangle, as thumbgal
    reads a .glb: every triangle a face, terminal type = material name, colour = base colour
    factor × mean COLOR_0 of the triangle's vertices, linear → sRGB."""
    import trimesh

    scene = trimesh.load(path, process=False, force="scene")
    tris, terms, colors, names, verts = [], [], [], [], []
    for node in scene.graph.nodes_geometry:
        transform, geom_name = scene.graph[node]
        g = scene.geometry[geom_name]
        v = trimesh.transformations.transform_points(g.vertices, transform)
        faces = np.asarray(g.faces)
        material = getattr(g.visual, "material", None)
        name = (material.name if material is not None and material.name else None) or geom_name or "default"
        if name not in names:
            names.append(name)
        base = np.ones(3)
        factor = getattr(material, "baseColorFactor", None)
        if factor is not None:
            base = np.asarray(factor[:3], dtype=np.float64) / 255.0
        vc = getattr(g.visual, "vertex_attributes", {}).get("color")
        if vc is None and getattr(g.visual, "kind", None) == "vertex":
            vc = g.visual.vertex_colors
        if vc is not None:
            vc = np.asarray(vc, dtype=np.float64)[:, :3]
            if vc.max() > 1.0:
                vc = vc / 255.0
            tint = vc[faces].mean(axis=1)
        else:
            tint = np.ones((len(faces), 3))
        if np.linalg.det(transform[:3, :3]) < 0:
            faces = faces[:, [0, 2, 1]]
        tris.append(v[faces])
        verts.append(v)
        terms.append(np.full(len(faces), names.index(name), dtype=np.int32))
        colors.append(linear_to_srgb(base * tint))
    return {
        "triangles": np.concatenate(tris),
        "vertices": np.concatenate(verts),
        "terminal": np.concatenate(terms),
        "color": np.concatenate(colors),
        "terminal_names": names,
    }


# ---------------------------------------------------------------------------------------------
# preparation (per sample, timed): face tables, bounding sphere, VTK geometry


def minimal_sphere(points):
    """Exact minimal enclosing sphere: Welzl (move-to-front, iterative) over the convex hull's
    vertices, the only points that can touch it."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, dtype=np.float64)
    try:
        pts = pts[ConvexHull(pts).vertices]
    except Exception:  # flat or degenerate (qhull refuses it): every distinct point
        pts = np.unique(pts, axis=0)
    rng = np.random.default_rng(0)
    P = [tuple(p) for p in pts[rng.permutation(len(pts))].tolist()]

    # The points are few (a building's hull has tens of vertices): plain floats beat numpy here.
    def sub(a, b):
        return (a[0] - b[0], a[1] - b[1], a[2] - b[2])

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    def comb(a, s, b, t, c=None, u=0.0):  # s·a + t·b (+ u·c)
        if c is None:
            return (s * a[0] + t * b[0], s * a[1] + t * b[1], s * a[2] + t * b[2])
        return (s * a[0] + t * b[0] + u * c[0], s * a[1] + t * b[1] + u * c[1], s * a[2] + t * b[2] + u * c[2])

    def inside(c, r2, p):
        d = sub(p, c)
        return dot(d, d) <= r2 * (1 + 1e-7) + 1e-12

    def ball2(a, b):
        c = comb(a, 0.5, b, 0.5)
        d = sub(a, c)
        return c, dot(d, d)

    def ball3(a, b, c):
        ab, ac = sub(b, a), sub(c, a)
        n = cross(ab, ac)
        denom = 2.0 * dot(n, n)
        if denom < 1e-18:  # colinear: the two farthest points span the ball
            return max((ball2(a, b), ball2(a, c), ball2(b, c)), key=lambda x: x[1])
        off = comb(cross(n, ab), dot(ac, ac) / denom, cross(ac, n), dot(ab, ab) / denom)
        return (a[0] + off[0], a[1] + off[1], a[2] + off[2]), dot(off, off)

    def ball4(a, b, c, d):
        u, v, w = sub(b, a), sub(c, a), sub(d, a)
        det = 2.0 * dot(u, cross(v, w))
        if abs(det) < 1e-14:  # coplanar: the smallest three-point ball that holds all four
            balls = [ball3(a, b, c), ball3(a, b, d), ball3(a, c, d), ball3(b, c, d)]
            holding = [x for x in balls if all(inside(x[0], x[1], p) for p in (a, b, c, d))]
            return min(holding, key=lambda x: x[1]) if holding else balls[0]
        off = comb(cross(v, w), dot(u, u) / det, cross(w, u), dot(v, v) / det, cross(u, v), dot(w, w) / det)
        return (a[0] + off[0], a[1] + off[1], a[2] + off[2]), dot(off, off)

    c, r2 = P[0], 0.0
    for i in range(1, len(P)):
        if inside(c, r2, P[i]):
            continue
        c, r2 = P[i], 0.0
        for j in range(i):
            if inside(c, r2, P[j]):
                continue
            c, r2 = ball2(P[i], P[j])
            for k in range(j):
                if inside(c, r2, P[k]):
                    continue
                c, r2 = ball3(P[i], P[j], P[k])
                for q in range(k):
                    if not inside(c, r2, P[q]):
                        c, r2 = ball4(P[i], P[j], P[k], P[q])
    return np.asarray(c, dtype=np.float64), math.sqrt(r2)


def prepare(model):
    tri = model["triangles"]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    keep = double_area * 0.5 > MIN_FACE_AREA
    tri, cross, double_area = tri[keep], cross[keep], double_area[keep]
    faces = {
        "triangles": tri,
        "area": 0.5 * double_area,
        "normal": cross / double_area[:, None],
        "terminal": model["terminal"][keep],
        "luma": model["color"][keep] @ np.array([0.2126, 0.7152, 0.0722]),
        "terminal_count": len(model["terminal_names"]),
    }
    t0 = time.perf_counter()
    faces["sphere"] = minimal_sphere(model["vertices"])
    faces["sphere_s"] = time.perf_counter() - t0
    return faces


def vtk_polydata(faces):
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    t = len(faces["triangles"])
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(faces["triangles"].reshape(-1, 3).astype(np.float32), deep=True))
    cells = vtk.vtkCellArray()
    offsets = numpy_to_vtkIdTypeArray(np.arange(0, 3 * t + 1, 3, dtype=np.int64), deep=True)
    conn = numpy_to_vtkIdTypeArray(np.arange(3 * t, dtype=np.int64), deep=True)
    cells.SetData(offsets, conn)
    ids = np.arange(1, t + 1, dtype=np.uint32)
    rgb = np.stack([ids & 0xFF, (ids >> 8) & 0xFF, (ids >> 16) & 0xFF], axis=1).astype(np.uint8)
    colors = numpy_to_vtk(rgb, deep=True, array_type=vtk.VTK_UNSIGNED_CHAR)
    colors.SetName("face_id")
    pd = vtk.vtkPolyData()
    pd.SetPoints(points)
    pd.SetPolys(cells)
    pd.GetCellData().SetScalars(colors)
    return pd


# ---------------------------------------------------------------------------------------------
# rendering


class Renderer:
    def __init__(self, res):
        import vtk

        self.res = res
        self.window = vtk.vtkRenderWindow()
        self.window.SetOffScreenRendering(1)
        self.window.SetMultiSamples(0)
        self.window.SetSize(res, res)
        self.renderer = vtk.vtkRenderer()
        self.renderer.SetBackground(0.0, 0.0, 0.0)
        self.renderer.UseFXAAOff()
        self.renderer.SetUseDepthPeeling(0)
        self.renderer.AutomaticLightCreationOff()
        self.window.AddRenderer(self.renderer)
        self.mapper = vtk.vtkPolyDataMapper()
        self.mapper.SetScalarModeToUseCellData()
        self.mapper.SetColorModeToDirectScalars()
        self.mapper.ScalarVisibilityOn()
        self.mapper.InterpolateScalarsBeforeMappingOff()
        self.actor = vtk.vtkActor()
        self.actor.SetMapper(self.mapper)
        prop = self.actor.GetProperty()
        prop.LightingOff()
        prop.SetInterpolationToFlat()
        prop.SetAmbient(0.0)
        prop.SetDiffuse(1.0)
        prop.SetSpecular(0.0)
        prop.BackfaceCullingOff()
        self.renderer.AddActor(self.actor)
        self.rgba = vtk.vtkUnsignedCharArray()
        self.depth = vtk.vtkFloatArray()

    def render(self, polydata, eye, target, near, far, want_depth):
        from vtk.util.numpy_support import vtk_to_numpy

        self.mapper.SetInputData(polydata)
        cam = self.renderer.GetActiveCamera()
        cam.SetPosition(*eye)
        cam.SetFocalPoint(*target)
        cam.SetViewUp(0.0, 1.0, 0.0)
        cam.SetViewAngle(FOV_Y_DEG)
        cam.SetClippingRange(near, far)
        self.window.Render()
        r = self.res
        self.window.GetRGBACharPixelData(0, 0, r - 1, r - 1, 0, self.rgba)
        px = vtk_to_numpy(self.rgba).reshape(r, r, 4)[::-1]  # OpenGL rows run bottom-up
        ids = px[..., 0].astype(np.uint32) | (px[..., 1].astype(np.uint32) << 8) | (px[..., 2].astype(np.uint32) << 16)
        depth = None
        if want_depth:
            self.window.GetZbufferData(0, 0, r - 1, r - 1, self.depth)
            depth = vtk_to_numpy(self.depth).reshape(r, r)[::-1]
        return ids, depth


def camera(sphere, azimuth, elevation):
    c, rho = sphere
    rho = max(rho, 1e-6)
    d = rho / math.sin(math.radians(0.5 * FOV_Y_DEG))
    phi, theta = math.radians(azimuth), math.radians(elevation)
    direction = np.array([math.cos(theta) * math.sin(phi), math.sin(theta), math.cos(theta) * math.cos(phi)])
    eye = c + direction * d
    z = direction
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return eye, np.stack([x, y, z]), (d - rho) * 0.99, (d + rho) * 1.01


# ---------------------------------------------------------------------------------------------
# measures


_weights_cache = {}


def solid_angle_weights(res):
    if res not in _weights_cache:
        f = 0.5 * res / math.tan(math.radians(0.5 * FOV_Y_DEG))
        coord = np.arange(res) + 0.5 - 0.5 * res
        dx, dy = np.meshgrid(coord, coord)
        _weights_cache[res] = f / (dx * dx + dy * dy + f * f) ** 1.5
    return _weights_cache[res]


def measures(ids, depth, faces, eye, rotation, near, far, res, extra):
    F = len(faces["area"])
    l = res / math.sqrt(2.0)
    mask = ids > 0
    n = int(mask.sum())
    a = np.zeros(8)
    out_extra = [0.0, 0.0, 0.0]
    if n == 0:
        return a, out_extra
    counts = np.bincount(ids.ravel(), minlength=F + 1)[: F + 1]
    visible = counts[1:] > 0
    a[0] = 4.0 / math.pi * n / (res * res)
    a[1] = math.log(faces["area"][visible].sum() + 1.0) / math.log(1e6)
    pad = np.pad(mask, 1)
    s = int((pad[1:, :] != pad[:-1, :]).sum() + (pad[:, 1:] != pad[:, :-1]).sum())
    a[2] = math.log(s / l) / math.log(16.0) if s else 0.0
    # per-face view-space normal, flipped towards the camera (thumbgal flips where n·ray > 0)
    nv = faces["normal"] @ rotation.T
    away = np.einsum("ij,ij->i", faces["triangles"][:, 0] - eye, faces["normal"]) > 0
    nv[away] *= -1
    shade = np.full(F, AMBIENT)
    for d, intensity in LIGHTS:
        d = np.asarray(d) / np.linalg.norm(d)
        shade += intensity * np.maximum(nv @ d, 0.0)
    lum = np.floor(np.clip(faces["luma"] * shade, 0.0, 1.0) * 255.0 + 0.5) / 255.0
    c = counts[1:]
    mean = (c * lum).sum() / n
    a[3] = 2.0 * math.sqrt(max((c * (lum - mean) ** 2).sum() / n, 0.0))
    up = nv[:, 1] >= np.abs(nv[:, 0])
    left = ~up & (nv[:, 0] < 0)
    right = ~up & ~left
    nl, nr = int(c[left].sum()), int(c[right].sum())
    a[4] = 0.5 if nl + nr == 0 else nl / (nl + nr)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    h, w = rows[-1] - rows[0] + 1, cols[-1] - cols[0] + 1
    q = math.log(h / w) / math.log(l)
    a[5] = (q + 1.0) / 2.0
    term_pixels = np.bincount(faces["terminal"], weights=c, minlength=faces["terminal_count"])
    types = int((term_pixels > 0).sum())
    a[6] = math.log(types) / math.log(100.0) if types else 0.0
    weight_per_face = np.bincount(ids.ravel(), weights=solid_angle_weights(res).ravel(), minlength=F + 1)[1 : F + 1]
    t = np.bincount(faces["terminal"], weights=weight_per_face, minlength=faces["terminal_count"])
    p = t[t > 0] / t.sum()
    a[7] = float(-(p * np.log(p)).sum() / math.log(100.0))
    if extra:
        out_extra[0] = visible.sum() / F
        # Vazquez et al.: faces' projected solid angles, the background as face 0
        wall = solid_angle_weights(res)
        pa = np.concatenate([[wall[~mask].sum()], weight_per_face[weight_per_face > 0]]) / wall.sum()
        pa = pa[pa > 0]
        out_extra[1] = float(-(pa * np.log2(pa)).sum())
        z = depth[mask].astype(np.float64)
        z_eye = near * far / (far - z * (far - near))
        out_extra[2] = float(z_eye.std() / (2.0 * faces["sphere"][1]))
    return np.clip(a, 0.0, 1.0), out_extra


# ---------------------------------------------------------------------------------------------
# measure: the timed loop


def measure(args):
    root = Path(args.models)
    manifest = json.loads((root / "manifest.json").read_text())
    files = manifest["models"][: args.limit] if args.limit else manifest["models"]
    az, el = manifest["view"]["azimuth"], manifest["view"]["elevation"]
    extra = args.measures == "all"
    renderer = Renderer(args.res)

    # Warm-up, untimed: VTK compiles its shaders on the first render (as thumbgal's best-view
    # pass warms its pipelines before the timed sampling run).
    warm = prepare(load_model(root / files[0]))
    eye, rot, near, far = camera(warm["sphere"], az, el)
    renderer.render(vtk_polydata(warm), eye, warm["sphere"][0], near, far, extra)

    t = {"load": 0.0, "prepare": 0.0, "sphere": 0.0, "render": 0.0, "measure": 0.0}
    vectors, extras, triangles = [], [], 0
    wall0 = time.perf_counter()
    for name in files:
        t0 = time.perf_counter()
        model = load_model(root / name)
        t1 = time.perf_counter()
        faces = prepare(model)
        eye, rot, near, far = camera(faces["sphere"], az, el)
        pd = vtk_polydata(faces)
        t2 = time.perf_counter()
        t["sphere"] += faces["sphere_s"]
        ids, depth = renderer.render(pd, eye, faces["sphere"][0], near, far, extra)
        t3 = time.perf_counter()
        a, e = measures(ids, depth, faces, eye, rot, near, far, args.res, extra)
        t4 = time.perf_counter()
        t["load"] += t1 - t0
        t["prepare"] += t2 - t1
        t["render"] += t3 - t2
        t["measure"] += t4 - t3
        triangles += len(faces["area"])
        vectors.append(a)
        extras.append(e)
    wall = time.perf_counter() - wall0
    n = len(files)
    analysis = t["prepare"] + t["render"] + t["measure"]
    record = {
        "samples": n,
        "resolution": args.res,
        "measures": args.measures,
        "triangles": triangles,
        "view": manifest["view"],
        "ms": {k: v * 1e3 for k, v in t.items()} | {"analysis": analysis * 1e3, "wall": wall * 1e3},
        "samples_per_s": {"analysis": n / analysis, "with_load": n / wall},
        "versions": versions(renderer),
    }
    if args.vectors:
        with open(args.vectors, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["model"] + SPEC_NAMES + (EXTRA_NAMES if extra else []))
            for name, a, e in zip(files, vectors, extras):
                w.writerow([name] + [f"{x:.7g}" for x in a] + ([f"{x:.7g}" for x in e] if extra else []))
    if args.json:
        print(json.dumps(record))
    else:
        ms = record["ms"]
        print(
            f"peer: {n} models at {args.res}² ({args.measures}): {record['samples_per_s']['analysis']:.1f} samples/s "
            f"analysis (prepare {ms['prepare']:.0f} ms of which bounding sphere {ms['sphere']:.0f} ms, render+readback {ms['render']:.0f} ms, measures "
            f"{ms['measure']:.0f} ms), {record['samples_per_s']['with_load']:.1f} samples/s with load "
            f"({ms['load']:.0f} ms)"
        )
    return vectors, extras, files


def versions(renderer):
    import trimesh
    import scipy
    import vtk

    info = renderer.window.ReportCapabilities()
    gl = {}
    for line in info.splitlines():
        if ":" in line and line.split(":", 1)[0].strip() in ("OpenGL vendor string", "OpenGL renderer string", "OpenGL version string"):
            k, v = line.split(":", 1)
            gl[k.strip()] = v.strip()
    return {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "trimesh": trimesh.__version__,
        "vtk": vtk.vtkVersion.GetVTKVersion(),
        "window": renderer.window.GetClassName(),
        "gl": gl,
    }


# ---------------------------------------------------------------------------------------------
# check: agreement with thumbgal


def compare(a, b):
    d = np.abs(np.asarray(a) - np.asarray(b))
    return {
        "models": len(d),
        "max_abs_diff": dict(zip(SPEC_NAMES, d.max(axis=0).round(6).tolist())),
        "mean_abs_diff": dict(zip(SPEC_NAMES, d.mean(axis=0).round(7).tolist())),
        "share_within_1e-3": dict(zip(SPEC_NAMES, (d <= 1e-3).mean(axis=0).round(4).tolist())),
    }


def print_comparison(title, c):
    print(f"{title} ({c['models']} models):")
    print(f"  {'':<10}" + "".join(f"{k:>10}" for k in SPEC_NAMES))
    print(f"  {'max |d|':<10}" + "".join(f"{c['max_abs_diff'][k]:>10.2g}" for k in SPEC_NAMES))
    print(f"  {'mean |d|':<10}" + "".join(f"{c['mean_abs_diff'][k]:>10.2g}" for k in SPEC_NAMES))
    print(f"  {'<= 1e-3':<10}" + "".join(f"{c['share_within_1e-3'][k]:>10.3f}" for k in SPEC_NAMES))


def check(args):
    """The peer's vectors against thumbgal's: `thumbgal attrs FILE.glb --view AZ,EL --json`
    (cluster variant) on `--count` models spread over the set, then, with --peer-vectors, every
    model against a samples.csv of thumbgal run on the same .glb files (--against) and against
    the samples.csv of the rule-set gallery the models came from (polygon faces there, so a2
    counts whole polygons where the .glb has triangles)."""
    root = Path(args.models)
    manifest = json.loads((root / "manifest.json").read_text())
    az, el = manifest["view"]["azimuth"], manifest["view"]["elevation"]
    files = manifest["models"]
    renderer = Renderer(args.res)
    pick = files if args.count <= 0 else sorted({files[int(i)] for i in np.linspace(0, len(files) - 1, args.count)})
    report = {"view": manifest["view"], "attrs": []}
    peer_v, tg_v, bad_ids = [], [], 0
    for name in pick:
        faces = prepare(load_model(root / name))
        eye, rot, near, far = camera(faces["sphere"], az, el)
        ids, depth = renderer.render(vtk_polydata(faces), eye, faces["sphere"][0], near, far, False)
        bad_ids += int((ids > len(faces["area"])).sum())
        a, _ = measures(ids, depth, faces, eye, rot, near, far, args.res, False)
        out = subprocess.run(
            [args.thumbgal, "attrs", str(root / name), "--view", f"{az},{el}", "--res", str(args.res), "--json"],
            check=True, capture_output=True, text=True,
        )
        tg = json.loads(out.stdout)["cluster"]
        peer_v.append(a)
        tg_v.append(tg)
        report["attrs"].append({"model": name, "peer": [round(x, 6) for x in a.tolist()], "thumbgal": [round(x, 6) for x in tg]})
    report["pixels_with_an_id_of_no_face"] = bad_ids
    report["against_attrs"] = compare(peer_v, tg_v)
    print(f"view azimuth {az}, elevation {el}; {bad_ids} pixels carried an ID of no face")
    for r in report["attrs"]:
        print(f"  {r['model']}  peer     " + " ".join(f"{x:.5f}" for x in r["peer"]))
        print(f"  {'':{len(r['model'])}}  thumbgal " + " ".join(f"{x:.5f}" for x in r["thumbgal"]))
    print_comparison("peer against `thumbgal attrs FILE.glb --view`", report["against_attrs"])
    if args.peer_vectors:
        with open(args.peer_vectors, newline="") as f:
            peer_rows = {r["model"]: [float(r[k]) for k in SPEC_NAMES] for r in csv.DictReader(f)}
        names = [n for n in files if n in peer_rows]
        if args.against:
            with open(args.against, newline="") as f:
                rows = {r["start_shape"]: [float(r[k]) for k in SPEC_NAMES] for r in csv.DictReader(f)}
            common = [n for n in names if n in rows]
            report["against_variant_gallery"] = compare([peer_rows[n] for n in common], [rows[n] for n in common])
            print_comparison(f"peer against thumbgal's gallery of the same .glb files ({args.against})", report["against_variant_gallery"])
        ref = manifest.get("thumbgal_vectors", {})
        common = [n for n in names if n in ref]
        if common:
            report["against_rules_gallery"] = compare([peer_rows[n] for n in common], [ref[n] for n in common])
            print_comparison("peer against the rule-set gallery's samples.csv (polygon faces)", report["against_rules_gallery"])
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(report, indent=1))


def summary(args):
    """The table of a `benches/peer/run` results folder: per sample count, each round's figures
    and the median over rounds, thumbgal's against the peer's."""
    root = Path(args.results)
    rows = {}
    for f in sorted(root.glob("*.json")):
        kind, n, r = f.stem.rsplit("-", 2)
        try:
            rows.setdefault(int(n), {}).setdefault(int(r), {})[kind] = json.loads(f.read_text())
        except json.JSONDecodeError:  # a run still writing it
            continue
    loads, others = {}, {}
    for f in sorted(root.glob("load-*.txt")):
        _, n, r = f.stem.rsplit("-", 2)
        loads[(int(n), int(r))] = f.read_text().split()
    for f in sorted(root.glob("*.time")):
        kind, n, r = f.stem.rsplit("-", 2)
        fields = f.read_text().split()
        if len(fields) == 4:
            others[(kind, int(n), int(r))] = float(fields[3])
    out = []
    for n in sorted(rows):
        table = []
        for r in sorted(rows[n]):
            d = rows[n][r]
            if not all(k in d for k in ("bench", "peer", "variants")):
                continue
            gpu = next(x for x in d["bench"]["runs"] if x["reduce"] == "gpu")
            samples = gpu["samples"]
            e = {
                "round": r,
                "samples": samples,
                "tg_total": gpu["samples_per_s"],
                "tg_gpu": samples / (gpu["wall_ms"]["gpu_submissions"] * 1e-3),
                "tg_prebuilt": d["variants"]["samples"] / (d["variants"]["timings_ms"]["attributes"] * 1e-3),
                "peer": d["peer"]["samples_per_s"]["analysis"],
                "peer_load": d["peer"]["samples_per_s"]["with_load"],
                "peer_no_sphere": samples / ((d["peer"]["ms"]["analysis"] - d["peer"]["ms"]["sphere"]) * 1e-3),
                "peer_all": d.get("peerall", {}).get("samples_per_s", {}).get("analysis", float("nan")),
                "peer_all_load": d.get("peerall", {}).get("samples_per_s", {}).get("with_load", float("nan")),
                "load": " ".join(loads.get((n, r), ["?"])[:3]),
                "others_bench": others.get(("bench", n, r), float("nan")),
                "others_peer": others.get(("peer", n, r), float("nan")),
            }
            e["r_total"] = e["tg_total"] / e["peer"]
            e["r_gpu"] = e["tg_gpu"] / e["peer"]
            e["r_prebuilt"] = e["tg_prebuilt"] / e["peer_load"]
            table.append(e)
        if not table:
            continue
        keys = [k for k in table[0] if k not in ("round", "load")]
        med = {k: float(np.median([e[k] for e in table])) for k in keys}
        # best: each figure's fastest round; the ratios between those bests
        best = {k: float(max(e[k] for e in table)) for k in keys}
        best["others_bench"] = best["others_peer"] = float("nan")
        best["r_total"] = best["tg_total"] / best["peer"]
        best["r_gpu"] = best["tg_gpu"] / best["peer"]
        best["r_prebuilt"] = best["tg_prebuilt"] / best["peer_load"]
        out.append({"samples": table[0]["samples"], "rounds": table, "median": med, "best": best})
        print(f"\n{table[0]['samples']} samples at 256², {len(table)} rounds (samples/s; ratio = thumbgal / peer)")
        head = ("round", "load avg", "others' cores (bench, peer)", "tg bench", "tg gpu-only", "tg .glb", "peer",
                "peer+load", "peer no sphere", "peer all", "all+load", "bench/peer", "gpu/peer", ".glb/peer+load")
        print("  | " + " | ".join(head) + " |")
        print("  | " + " | ".join("---" for _ in head) + " |")
        for e in table + [dict(med, round="median", load=""), dict(best, round="best", load="")]:
            oc = "" if math.isnan(e["others_bench"]) else f"{e['others_bench']:.2f}, {e['others_peer']:.2f}"
            cells = [str(e["round"]), e["load"], oc]
            cells += [f"{e[k]:.1f}" for k in (
                "tg_total", "tg_gpu", "tg_prebuilt", "peer", "peer_load", "peer_no_sphere", "peer_all", "peer_all_load")]
            cells += [f"{e[k]:.2f}" for k in ("r_total", "r_gpu", "r_prebuilt")]
            print("  | " + " | ".join(cells) + " |")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(out, indent=1))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export")
    e.add_argument("gallery")
    e.add_argument("rules")
    e.add_argument("models")
    e.add_argument("--thumbgal", default="thumbgal")
    m = sub.add_parser("measure")
    m.add_argument("models")
    m.add_argument("--res", type=int, default=256)
    m.add_argument("--measures", choices=["spec", "all"], default="spec")
    m.add_argument("--limit", type=int, default=0)
    m.add_argument("--json", action="store_true")
    m.add_argument("--vectors")
    c = sub.add_parser("check")
    c.add_argument("models")
    c.add_argument("--thumbgal", default="thumbgal")
    c.add_argument("--res", type=int, default=256)
    c.add_argument("--count", type=int, default=8)
    c.add_argument("--against", help="samples.csv of thumbgal on the same .glb files")
    c.add_argument("--peer-vectors", help="the --vectors CSV of a peer measure run on the same files")
    c.add_argument("--json-out", help="write the comparison as JSON here")
    s = sub.add_parser("summary")
    s.add_argument("results")
    s.add_argument("--json-out")
    args = p.parse_args()
    {"export": export, "measure": measure, "check": check, "summary": summary}[args.cmd](args)


if __name__ == "__main__":
    main()
