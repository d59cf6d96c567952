"""Open3D's side of the interoperability test (tests/test_interop.cpp).

  interop_open3d.py read FILE...   prints, as JSON, what Open3D reads of each file
  interop_open3d.py write DIR      writes a known cloud and mesh in every format Open3D
                                   writes, and prints them as JSON

Run with Debian's /usr/bin/python3 (python3-open3d). Standard input is not read.
"""
import json
import sys

import numpy as np
import open3d as o3d

# Open3D prints its warnings on stdout, where our JSON goes.
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


def rows(a):
    """A list of rows for JSON, with null where a value is NaN (JSON has no NaN)."""
    return [[None if not np.isfinite(v) else float(v) for v in r] for r in a]


def describe_cloud(pc):
    pts = np.asarray(pc.points)
    return {
        "points": len(pts),
        "positions": rows(pts),
        "normals": np.asarray(pc.normals).tolist() if pc.has_normals() else [],
        "colors": np.asarray(pc.colors).tolist() if pc.has_colors() else [],
    }


def read(files):
    out = {}
    for f in files:
        if f.endswith(".off"):
            m = o3d.io.read_triangle_mesh(f)
            out[f] = {"points": len(m.vertices), "positions": np.asarray(m.vertices).tolist(), "triangles": len(m.triangles)}
        else:
            # remove_nan_points=False: an organized cloud's NaN pixels are counted, not dropped.
            pc = o3d.io.read_point_cloud(f, remove_nan_points=False, remove_infinite_points=False)
            d = describe_cloud(pc)
            d["finite"] = int(np.isfinite(np.asarray(pc.points)).all(axis=1).sum()) if d["points"] else 0
            out[f] = d
    print(json.dumps(out))


def write(folder):
    rng = np.random.RandomState(1)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rng.rand(200, 3) * 100))
    n = rng.rand(200, 3) - 0.5
    pc.normals = o3d.utility.Vector3dVector(n / np.linalg.norm(n, axis=1, keepdims=True))
    pc.colors = o3d.utility.Vector3dVector(rng.randint(0, 256, (200, 3)) / 255.0)
    written = {}
    for name, kw in [("binary.pcd", {}), ("ascii.pcd", {"write_ascii": True}), ("compressed.pcd", {"compressed": True}),
                     ("binary.ply", {}), ("ascii.ply", {"write_ascii": True}), ("cloud.xyzn", {}), ("cloud.xyzrgb", {})]:
        path = folder + "/" + name
        if not o3d.io.write_point_cloud(path, pc, **kw):
            sys.exit("open3d could not write " + path)
        written[path] = describe_cloud(pc)
    mesh = o3d.geometry.TriangleMesh.create_box(2, 3, 4)
    mesh.compute_vertex_normals()
    for name, colour in [("normals.off", False), ("colours.off", True)]:
        if colour:
            mesh.vertex_colors = o3d.utility.Vector3dVector(rng.randint(0, 256, (8, 3)) / 255.0)
        path = folder + "/" + name
        if not o3d.io.write_triangle_mesh(path, mesh):
            sys.exit("open3d could not write " + path)
        written[path] = {"points": len(mesh.vertices), "positions": np.asarray(mesh.vertices).tolist(),
                         "normals": np.asarray(mesh.vertex_normals).tolist(), "triangles": len(mesh.triangles),
                         "colors": np.asarray(mesh.vertex_colors).tolist() if colour else []}
    print(json.dumps(written))


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("read", "write"):
        sys.exit(__doc__)
    read(sys.argv[2:]) if sys.argv[1] == "read" else write(sys.argv[2])
