"""The lab's question 4: the 1-star of the convex hull of 2 million Gaussian points.

Builds the hull with ``scipy.spatial.ConvexHull`` (qhull), then warpskin's CSR adjacency over
(a) all the input points (most of them unreferenced) and (b) the hull's own vertices only, and,
when a C++ compiler is at hand, a ``std::vector<std::set<int>>`` 1-star and a half-edge
structure in C++ (with a counting allocator, so their memory is measured, not estimated).
Also times the lab's question 6 (delete three consecutive vertices, update the adjacency).

    .venv/bin/python tools/hull_star.py [--points 2000000] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CPP = r"""
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <vector>

static size_t g_bytes = 0;
template <class T> struct Counting {
    using value_type = T;
    Counting() = default;
    template <class U> Counting(const Counting<U>&) {}
    T* allocate(size_t n) {
        g_bytes += n * sizeof(T);
        return static_cast<T*>(std::malloc(n * sizeof(T)));
    }
    void deallocate(T* p, size_t n) { g_bytes -= n * sizeof(T); std::free(p); }
    template <class U> bool operator==(const Counting<U>&) const { return true; }
    template <class U> bool operator!=(const Counting<U>&) const { return false; }
};
using Set = std::set<int, std::less<int>, Counting<int>>;
using Star = std::vector<Set, Counting<Set>>;

static double now() {
    auto since = std::chrono::steady_clock::now().time_since_epoch();
    return std::chrono::duration<double>(since).count();
}

int main(int argc, char** argv) {
    int V = std::atoi(argv[2]);
    FILE* f = std::fopen(argv[1], "rb");
    std::fseek(f, 0, SEEK_END);
    long F = std::ftell(f) / 12;
    std::fseek(f, 0, SEEK_SET);
    std::vector<int> faces(3 * F);
    if (std::fread(faces.data(), 4, 3 * F, f) != size_t(3 * F)) return 1;
    std::fclose(f);

    g_bytes = 0;
    double t0 = now();
    Star star(V);
    for (long j = 0; j < F; ++j)
        for (int k = 0; k < 3; ++k) star[faces[3 * j + k]].insert(int(j));
    double t1 = now();
    size_t star_bytes = g_bytes;

    // half-edge: per half-edge its target vertex, next and twin; per vertex one outgoing
    // half-edge; per face one half-edge. Twins are paired through a map of directed edges.
    g_bytes = 0;
    double t2 = now();
    std::vector<int, Counting<int>> he_vertex(3 * F), he_next(3 * F), he_twin(3 * F, -1);
    std::vector<int, Counting<int>> vertex_he(V, -1), face_he(F);
    {
        std::map<long long, int> open;  // (from, to) -> half-edge, for pairing
        for (long j = 0; j < F; ++j) {
            face_he[j] = int(3 * j);
            for (int k = 0; k < 3; ++k) {
                long h = 3 * j + k;
                int from = faces[3 * j + k], to = faces[3 * j + (k + 1) % 3];
                he_vertex[h] = to;
                he_next[h] = int(3 * j + (k + 1) % 3);
                if (vertex_he[from] < 0) vertex_he[from] = int(h);
                auto it = open.find((long long)to * V + from);
                if (it != open.end()) {
                    he_twin[h] = it->second;
                    he_twin[it->second] = int(h);
                    open.erase(it);
                } else {
                    open[(long long)from * V + to] = int(h);
                }
            }
        }
    }
    double t3 = now();
    size_t he_bytes = g_bytes;
    std::printf("{\"set_build_s\": %.6f, \"set_bytes\": %zu, ", t1 - t0, star_bytes);
    std::printf("\"halfedge_build_s\": %.6f, \"halfedge_bytes\": %zu}\n", t3 - t2, he_bytes);
    return 0;
}
"""


def topology_bytes(topology) -> int:
    """Bytes of the CSR 1-star (offsets + face indices)."""
    return int(topology.star_offsets.nbytes + topology.star_faces.nbytes)


def best_of(repeats, function):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def run_cpp(faces: np.ndarray, vertex_count: int) -> dict | None:
    compiler = shutil.which("g++") or shutil.which("c++")
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory() as folder:
        source = Path(folder) / "star.cpp"
        source.write_text(CPP)
        binary = Path(folder) / "star"
        subprocess.run([compiler, "-O2", "-std=c++17", str(source), "-o", str(binary)], check=True)
        data = Path(folder) / "faces.bin"
        np.ascontiguousarray(faces, dtype=np.int32).tofile(data)
        out = subprocess.run([str(binary), str(data), str(vertex_count)], check=True,
                             capture_output=True, text=True).stdout
    return json.loads(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", help="also write the numbers to this file")
    parser.add_argument("--device", default="cpu", help="Warp device of the build")
    args = parser.parse_args(argv)

    import warp as wp
    from scipy.spatial import ConvexHull

    wp.config.log_level = wp.LOG_WARNING
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from warpskin.topology import build_topology, remove_vertices_from_topology

    rng = np.random.default_rng(args.seed)
    points = rng.normal(size=(args.points, 3))
    start = time.perf_counter()
    hull = ConvexHull(points)
    qhull_s = time.perf_counter() - start
    faces = hull.simplices.astype(np.int32)
    # qhull does not orient its triangles; their orientation does not matter to the 1-star
    used = np.unique(faces)
    compact = np.searchsorted(used, faces).astype(np.int32)
    device = args.device
    build_topology(np.array([[0, 1, 2]]), 3, device=device)  # load the kernels once

    all_s, all_topology = best_of(args.repeats,
                                  lambda: build_topology(faces, args.points, device=device))
    hull_s, hull_topology = best_of(args.repeats,
                                    lambda: build_topology(compact, used.size, device=device))
    first = int(hull_topology.faces[0, 0])
    three = [first, first + 1, first + 2] if first + 2 < used.size else [0, 1, 2]
    remove_s, _ = best_of(args.repeats,
                          lambda: remove_vertices_from_topology(hull_topology, three))
    degrees = hull_topology.vertex_face_counts
    result = {
        "points": args.points,
        "qhull_s": qhull_s,
        "hull_vertices": int(used.size),
        "hull_faces": int(faces.shape[0]),
        "fraction_on_hull": used.size / args.points,
        "star_faces_min_mean_max": [int(degrees.min()), float(degrees.mean()), int(degrees.max())],
        "csr_all_points_build_s": all_s,
        "csr_all_points_bytes": topology_bytes(all_topology),
        "csr_hull_only_build_s": hull_s,
        "csr_hull_only_bytes": topology_bytes(hull_topology),
        "remove_three_vertices_s": remove_s,
        "cpu_count": os.cpu_count(),
    }
    cpp_all = run_cpp(faces, args.points)
    if cpp_all is not None:
        cpp_hull = run_cpp(compact, used.size)
        result.update({f"cpp_all_points_{k}": v for k, v in cpp_all.items()})
        result.update({f"cpp_hull_only_{k}": v for k, v in cpp_hull.items()})
    for key, value in result.items():
        print(f"{key:36s} {value}")
    if args.json:
        from warpskin.atomic import atomic_write_path

        with atomic_write_path(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
