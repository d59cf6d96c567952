#!/usr/bin/python3
"""Open3D's multiway registration as the peer of bench_registration: point-to-plane ICP
with a Tukey kernel over three voxel levels on ring and skip-one edges (with the
wrap-arounds), then a pose graph, tuned as docs/registration.md describes (scales as
fractions of the part's diagonal). Reads FOLDER/view_N.ply (camera frames, with normals)
and FOLDER/priors.json (world_from_view per view, row-major 4x4); writes
FOLDER/open3d.json: the poses and the seconds registration took.

With --no-prior, each neighbouring pair (v, v+1, the loop closed) is aligned by Open3D's
FPFH features and RANSAC with its mutual filter (the voxel and radii of its own global
registration tutorial, scaled to the part's diagonal), then point-to-plane ICP; writes
FOLDER/open3d_pairs.json: each pair's motion, whether its fitness passed, and the seconds.

    /usr/bin/python3 bench/open3d_registration.py FOLDER DIAGONAL [--no-prior]
"""
import json
import sys
import time

import numpy as np
import open3d as o3d


def no_prior(folder, diag, views):
    reg = o3d.pipelines.registration
    voxel = 0.02 * diag
    t0 = time.perf_counter()
    reduced, features = [], []
    for c in views:
        d = c.voxel_down_sample(voxel)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        d.orient_normals_towards_camera_location(np.zeros(3))
        reduced.append(d)
        features.append(reg.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)))
    pairs = []
    n = len(views)
    for v in range(n):
        s, t = v, (v + 1) % n
        r = reg.registration_ransac_based_on_feature_matching(
            reduced[s], reduced[t], features[s], features[t], True, 1.5 * voxel,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
            reg.RANSACConvergenceCriteria(100000, 0.999))
        icp = reg.registration_icp(reduced[s], reduced[t], 1.5 * voxel, r.transformation,
                                   reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.75 * voxel)))
        pairs.append({"source": s, "target": t, "accepted": bool(icp.fitness >= 0.3),
                      "fitness": icp.fitness, "target_from_source": icp.transformation.reshape(-1).tolist()})
    seconds = time.perf_counter() - t0
    json.dump({"pairs": pairs, "seconds": seconds}, open(f"{folder}/open3d_pairs.json", "w"))


def main():
    folder, diag = sys.argv[1], float(sys.argv[2])
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    priors = [np.array(p).reshape(4, 4) for p in json.load(open(f"{folder}/priors.json"))]
    n = len(priors)
    views = [o3d.io.read_point_cloud(f"{folder}/view_{v}.ply") for v in range(n)]
    if "--no-prior" in sys.argv:
        no_prior(folder, diag, views)
        return
    t0 = time.perf_counter()
    voxels = [diag * f for f in (4 / 150, 2 / 150, 1 / 150)]
    reaches = [diag * f for f in (8 / 150, 4 / 150, 1.5 / 150)]
    iterations = [50, 30, 30]
    pyramids = []
    for c in views:
        levels = []
        for vox in voxels:
            d = c.voxel_down_sample(vox)
            d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * vox, max_nn=30))
            d.orient_normals_towards_camera_location(np.zeros(3))
            levels.append(d)
        pyramids.append(levels)

    def pair(i, j):
        # Source j onto target i, from the priors: T_ij = prior_i^-1 prior_j.
        T = np.linalg.inv(priors[i]) @ priors[j]
        for lv in range(3):
            loss = o3d.pipelines.registration.TukeyLoss(k=reaches[lv] / 2)
            est = o3d.pipelines.registration.TransformationEstimationPointToPlane(loss)
            r = o3d.pipelines.registration.registration_icp(
                pyramids[j][lv], pyramids[i][lv], reaches[lv], T, est,
                o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations[lv]))
            T = r.transformation
        info = o3d.pipelines.registration.get_information_matrix_from_point_clouds(
            pyramids[j][2], pyramids[i][2], reaches[2], T)
        return T, info

    graph = o3d.pipelines.registration.PoseGraph()
    for v in range(n):
        graph.nodes.append(o3d.pipelines.registration.PoseGraphNode(np.linalg.inv(priors[0]) @ priors[v]))
    for step in (1, 2):
        for i in range(n):
            j = (i + step) % n
            if step == 2 and n < 4:
                continue
            T, info = pair(i, j)
            # T maps j into i: the edge from source j to target i.
            graph.edges.append(o3d.pipelines.registration.PoseGraphEdge(j, i, T, info, uncertain=step == 2))
    # Its stop tests compare steps with poses that include camera offsets: tighten them.
    criteria = o3d.pipelines.registration.GlobalOptimizationConvergenceCriteria()
    criteria.min_relative_increment = 1e-12
    criteria.min_relative_residual_increment = 1e-12
    criteria.min_right_term = 1e-12
    criteria.min_residual = 1e-12
    option = o3d.pipelines.registration.GlobalOptimizationOption(
        max_correspondence_distance=reaches[2], edge_prune_threshold=0.25, reference_node=0)
    o3d.pipelines.registration.global_optimization(
        graph, o3d.pipelines.registration.GlobalOptimizationLevenbergMarquardt(), criteria, option)
    seconds = time.perf_counter() - t0
    poses = [(priors[0] @ node.pose).reshape(-1).tolist() for node in graph.nodes]
    json.dump({"poses": poses, "seconds": seconds}, open(f"{folder}/open3d.json", "w"))


if __name__ == "__main__":
    main()
