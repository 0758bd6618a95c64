"""The spatial robot against its peers, in one run: the C++ of JohnDTill/
ContinuumRobotExamples (built here with g++ and its bundled Eigen), plain SciPy
shooting, and contforce (jit + vmap).

Run:  python benchmarks/spatial_peers.py --peer PATH [--points 4096] [--reps 20]

The single-call latency (one jitted call for one point, as a real-time loop makes) is
measured twice: in this process, and in a child process pinned to one core before JAX
starts (`bench_latency.use_cores`; XLA then sizes its CPU thread pool to that core,
and coordinating a larger pool is most of a single call's time).

PATH is a checkout of https://github.com/JohnDTill/ContinuumRobotExamples (a work
tree, or a bare git directory: its `Library/` and `01_Statics/` are read with
`git archive`). Nothing is downloaded. Without `--peer` the C++ rows are left out.

The robot and load are the peer's Kirchhoff example (`06_Tendon_Robot_Variants/Cpp_1`):
L = 0.5 m, a solid 1 mm rod, E = 200 GPa, G = 80 GPa, 8000 kg/m³ under gravity along
x, four straight tendons at 15.06 mm, tensions (15, 0, 0, 0) N. Their source is
compiled with three edits made here, in a temporary folder, that leave their model
alone: the tensions and a tip force become settable (the force enters their distal
balance as R(L)ᵀF), their RK4 point count becomes a compile-time parameter, and
their `main` is renamed so that a timing driver can call their shooting solve
(`solveLevenbergMarquardt<shootingFunction>` from zero, as their example does).
Their J and C are forward differences, one warm-started solve per perturbed input
(4 tensions, 3 force components).

Printed: agreement with contforce's converged tip (and how it shrinks with their
point count), the times, and the ratios the README reports.
"""

import argparse
import dataclasses
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from scipy.optimize import root

from bench_latency import use_cores  # benchmarks/ is on the path when run as a script
from contforce import UnrolledRungeKutta
from contforce.spatial import SpatialSolver, SpatialTendonRobot, Tendon
from contforce.spatial import approximate_slope as _approximate_slope

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from spatial_reference import RefRod, straight  # the SciPy shooting baseline

OFFSET = 0.01506
TAU = np.array([15.0, 0.0, 0.0, 0.0])
GRAVITY = np.array([9.81, 0.0, 0.0])
PEER_FD = 1e-3  # forward-difference step of the peer's J and C (N): its solve stops at |r| <= 1e-6
SCIPY_FD = 1e-4  # the same for SciPy (its root find converges to |r| ~ 1e-12)

DRIVER = r"""
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include "peer_main.cpp"

static Vector3d tip(const VectorXd& guess){
    shootingFunction(guess);
    return Y.block<3,1>(0, Y.cols() - 1);
}

int main(int argc, char** argv){
    int reps = std::atoi(argv[1]);
    VectorXd t(4);
    for(int i = 0; i < 4; i++) t(i) = std::atof(argv[2 + i]);
    Vector3d F(std::atof(argv[6]), std::atof(argv[7]), std::atof(argv[8]));
    double h = std::atof(argv[9]);
    double sos_tol = std::atof(argv[10]);  // their default: 1e-12 (|r| <= 1e-6)
    tau = t; F_tip = F;
    VectorXd sol;
    auto t0 = std::chrono::steady_clock::now();
    for(int r = 0; r < reps; r++) sol = solveLevenbergMarquardt<shootingFunction>(Vector6d::Zero(), sos_tol);
    auto t1 = std::chrono::steady_clock::now();
    Vector3d p = tip(sol);
    MatrixXd JC(3, 7);
    auto t2 = std::chrono::steady_clock::now();
    for(int r = 0; r < reps; r++){
        for(int k = 0; k < 7; k++){
            if(k < 4) tau(k) += h; else F_tip(k - 4) += h;
            VectorXd s = solveLevenbergMarquardt<shootingFunction>(sol, sos_tol);
            JC.col(k) = (tip(s) - p) / h;
            tau = t; F_tip = F;
        }
    }
    auto t3 = std::chrono::steady_clock::now();
    double solve_s = std::chrono::duration<double>(t1 - t0).count() / reps;
    double fd_s = std::chrono::duration<double>(t3 - t2).count() / reps;
    std::printf("p %.17g %.17g %.17g\n", p(0), p(1), p(2));
    std::printf("times %.9g %.9g\n", solve_s, fd_s);
    for(int i = 0; i < 3; i++){
        std::printf("JC");
        for(int k = 0; k < 7; k++) std::printf(" %.12g", JC(i, k));
        std::printf("\n");
    }
    return 0;
}
"""


def _edit(source: str) -> str:
    """The three edits to the peer's Kirchhoff example (see the module docstring)."""
    edits = [
        (r"const VectorXd tau = Vector4d\(15,0,0,0\);",
         "VectorXd tau = Vector4d(15,0,0,0);\nVector3d F_tip = Vector3d::Zero();"),
        (r"ode4<kirchhoffTendonRobotOde>\(y0, L\)", "ode4<kirchhoffTendonRobotOde, PEER_N>(y0, L)"),
        (r"Vector3d force_error = -nbL;",
         "Vector3d force_error = -nbL + Map<Matrix3d>(&Y(3, Y.cols() - 1)).transpose() * F_tip;"),
        (r"int main\(int, char\*\*\)\{", "int peer_example_main(int, char**){"),
    ]
    for pattern, replacement in edits:
        source, n = re.subn(pattern, replacement, source)
        if n != 1:
            raise SystemExit(f"the peer's Cpp_1/main.cpp has changed: {pattern!r} matched {n} times")
    return source


def build_peer(peer: Path, work: Path, points: tuple[int, ...]) -> dict[int, Path]:
    """Compile the peer's example for each RK4 point count; returns the executables."""
    src = work / "peer"
    if (peer / "Library").is_dir():
        src = peer
    else:  # a bare git directory
        src.mkdir()
        archive = subprocess.run(["git", "--git-dir", str(peer), "archive", "HEAD", "Library",
                                  "01_Statics/06_Tendon_Robot_Variants/Cpp_1"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    example = src / "01_Statics/06_Tendon_Robot_Variants/Cpp_1/main.cpp"
    (work / "peer_main.cpp").write_text(_edit(example.read_text()))
    (work / "driver.cpp").write_text(DRIVER)
    exes = {}
    for n in points:
        exe = work / f"peer_{n}"
        subprocess.run(["g++", "-O3", "-march=native", "-DNDEBUG", "-w", f"-DPEER_N={n}", "-I", str(src / "Library"),
                        "-I", str(work), str(work / "driver.cpp"), "-o", str(exe)], check=True)
        exes[n] = exe
    return exes


def run_peer(exe: Path, reps: int, tau, force, sos_tol=1e-12):
    out = subprocess.run([str(exe), str(reps), *map(repr, map(float, tau)), *map(repr, map(float, force)),
                          repr(PEER_FD), repr(sos_tol)], check=True, capture_output=True, text=True).stdout.split("\n")
    p = np.array([float(x) for x in out[0].split()[1:]])
    solve_s, fd_s = (float(x) for x in out[1].split()[1:])
    JC = np.array([[float(x) for x in line.split()[1:]] for line in out[2:5]])
    return p, solve_s, fd_s, JC


def contforce_robot(steps=24, jacobian_steps=3, solver=None):
    solver = solver or SpatialSolver(steps=steps, jacobian_steps=jacobian_steps)
    return SpatialTendonRobot(
        length=0.5, radius=1e-3, youngs_modulus=200e9, shear_modulus=80e9, density=8000.0,
        gravity=GRAVITY, tendons=tuple(Tendon.straight(OFFSET, angle=k * np.pi / 2) for k in range(4)),
        solver=solver)


def _dopri8(steps, root_finder):
    """Dormand--Prince 8(7) in `steps` steps over the backbone, its stages unrolled, and
    Newton's slope from one Tsit5 step."""
    return SpatialSolver(ode_solver=UnrolledRungeKutta(diffrax.Dopri8.tableau, 8), steps=steps, min_piece_steps=1,
                         jacobian_steps=1, jacobian_solver=UnrolledRungeKutta(), root_finder=root_finder)


# contforce's settings, each timed, and each checked in the run against the converged
# solution over every benchmarked point (the issue asks for 1e-9 m): the default's
# integrator (24 Tsit5 steps, Newton's slope from 3), and two tuned for this robot,
# with Dormand--Prince 8(7) over the whole backbone in 3 or 2 steps and Newton's slope
# from one Tsit5 step; the second also keeps that slope from the first iteration
# (optimistix's chord method). On the default robot's envelope (docs/models.md)
# their slope fails at many points, which the exact-Newton retry rescues
# (`SpatialSolver.retry_exact`), and 2 Dopri8 steps are too few for its bends (README).
SETTINGS = (
    ("24 Tsit5 steps, slope from 3", dict(steps=24, jacobian_steps=3)),
    ("3 Dopri8 steps, Newton", dict(solver=_dopri8(3, optx.Newton(rtol=1e-10, atol=1e-10)))),
    ("2 Dopri8 steps, chord", dict(solver=_dopri8(2, optx.Chord(rtol=1e-10, atol=1e-10)))),
)


def scipy_rod():
    E, G, r = 200e9, 80e9, 1e-3
    A, I = np.pi * r**2, np.pi * r**4 / 4
    return RefRod(L=0.5, Kse=np.diag([G * A, G * A, E * A]), Kbt=np.diag([E * I, E * I, 2 * G * I]),
                  tendons=[(straight(OFFSET * np.cos(k * np.pi / 2), OFFSET * np.sin(k * np.pi / 2)), None)
                           for k in range(4)],
                  f=8000.0 * A * GRAVITY)


START = time.perf_counter()


def log(msg):
    print(f"[{time.perf_counter() - START:6.0f} s] {msg}", flush=True)


def call_times(f, *args, reps):
    """The seconds of each of `reps` calls, each waited for, after a compiling call
    that is waited for too (JAX dispatches asynchronously: an unfinished warm-up call
    would otherwise be timed with the first); and the last call's output."""
    out = jax.block_until_ready(f(*args))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t0)
    return np.asarray(times), out


def timed(f, *args, reps):
    """The median of `call_times`, and the output."""
    times, out = call_times(f, *args, reps=reps)
    return float(np.median(times)), out


def single_calls(robot, reps):
    """`call_times` of single jitted calls (one point) of the tip pose and of pose +
    J + C at the benchmark's load: `((times, p), (times, (p, R, J, C)))`."""
    tau, force = jnp.asarray(TAU), jnp.zeros(3)
    return (call_times(jax.jit(lambda t, f: robot.tip_pose(t, f)[0]), tau, force, reps=reps),
            call_times(jax.jit(lambda t, f: robot.tip_pose_and_jacobians(t, f)[:4]), tau, force, reps=reps))


def latency_only(reps):
    """The child process's job: each setting's single-call times, one JSON line each."""
    for label, kwargs in SETTINGS:
        (pose, _), (pose_jc, _) = single_calls(contforce_robot(**kwargs), reps)
        print("LATENCY " + json.dumps(dict(label=label, pose=pose.tolist(), pose_jc=pose_jc.tolist())), flush=True)


def pinned_latency(reps, hoist_loops=False):
    """Each setting's single-call times in a child process pinned to one core (with
    `hoist_loops`, set up by `cf.configure_realtime_cpu(1)`: each while loop one kernel)."""
    out = subprocess.run([sys.executable, __file__, "--latency-only", "--cores", "1", "--single-reps", str(reps)]
                         + ["--hoist-loops"] * hoist_loops, check=True, capture_output=True, text=True).stdout
    rows = [json.loads(line[len("LATENCY "):]) for line in out.splitlines() if line.startswith("LATENCY ")]
    return {r["label"]: (np.asarray(r["pose"]), np.asarray(r["pose_jc"])) for r in rows}


def ms(times):
    return f"{np.median(times) * 1e3:.2f} ms (90th percentile {np.percentile(times, 90) * 1e3:.2f})"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peer", type=Path, help="a checkout (or bare git dir) of ContinuumRobotExamples")
    parser.add_argument("--points", type=int, default=4096, help="contforce batch size")
    parser.add_argument("--reps", type=int, default=20)
    parser.add_argument("--single-reps", type=int, default=500, help="single calls timed per setting")
    parser.add_argument("--scipy-reps", type=int, default=2)
    parser.add_argument("--cores", type=int, help="run on this many cores (before JAX starts; default all)")
    parser.add_argument("--hoist-loops", action="store_true",
                        help="compile each while loop into one kernel (cf.configure_realtime_cpu)")
    parser.add_argument("--latency-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    use_cores(args.cores, hoist_loops=args.hoist_loops)
    if args.latency_only:
        latency_only(args.single_reps)
        return
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}, "
          f"float64: {jax.config.jax_enable_x64}")
    force0 = np.zeros(3)

    # contforce: the converged reference (8x the default's steps), then each setting.
    reference = contforce_robot(steps=192)
    p_ref = np.asarray(reference.tip_pose(TAU, force0)[0])
    _, _, J_ref, C_ref, _ = reference.tip_pose_and_jacobians(TAU, force0)
    JC_ref = np.hstack([np.asarray(J_ref[:3]), np.asarray(C_ref[:3])])
    rng = np.random.default_rng(0)
    n = args.points
    taus = jnp.asarray(TAU + rng.uniform(-1.0, 1.0, (n, 4)).clip(-TAU, None))
    d = rng.normal(size=(n, 3))
    forces = jnp.asarray(0.05 * d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0, 1, (n, 1)) ** (1 / 3))
    ref_batch = jax.jit(jax.vmap(lambda t, f: reference.solve(t, f).position))(taus, forces)
    measured = []
    for label, kwargs in SETTINGS:
        robot = contforce_robot(**kwargs)
        (t_pose, p_cf), (t_pose_jc, (_, _, J, C)) = single_calls(robot, args.single_reps)
        batch_pose = jax.jit(jax.vmap(lambda t, f, robot=robot: robot.solve(t, f)))
        batch_jc = jax.jit(jax.vmap(lambda t, f, robot=robot: robot.tip_pose_and_jacobians(t, f, throw=False)))
        b_pose, sol = timed(batch_pose, taus, forces, reps=3)
        b_jc, _ = timed(batch_jc, taus, forces, reps=3)
        err = float(np.linalg.norm(np.asarray(sol.position) - np.asarray(ref_batch), axis=1).max())
        if robot.solver.retry_exact and _approximate_slope(robot.solver):
            # The exact-Newton retry must cost nothing where no point fails (as here).
            bare = eqx.tree_at(lambda r: r.solver, robot, dataclasses.replace(robot.solver, retry_exact=False))
            b_bare, _ = timed(jax.jit(jax.vmap(lambda t, f, robot=bare: robot.solve(t, f))), taus, forces, reps=3)
            log(f"contforce, {label}: batched tip pose {b_pose / n * 1e3:.3f} ms per point with the retry loop, "
                f"{b_bare / n * 1e3:.3f} ms without it (retry_exact=False)")
        converged = int(jnp.sum(sol.converged))
        log(f"contforce, {label}: single {ms(t_pose)}, {ms(t_pose_jc)}; batched "
            f"{b_pose / n * 1e3:.3f} ms, {b_jc / n * 1e3:.3f} ms per point; {converged} of {n} converged, "
            f"Newton {int(sol.num_steps.max())} at most; max |tip - converged| {err:.1e} m over the {n} points")
        JC_k = np.hstack([np.asarray(J[:3]), np.asarray(C[:3])])
        log(f"  its J, C vs the converged ones: max |diff| {np.abs(JC_k - JC_ref).max():.1e} "
            f"(largest entry {np.abs(JC_ref).max():.2g})")
        measured.append((label, kwargs, t_pose, t_pose_jc, b_pose / n, b_jc / n, err, np.asarray(p_cf), JC_k))
    JC_cf = measured[0][8]  # the default's integrator: compared with SciPy's and the peer's J, C
    pinned = pinned_latency(args.single_reps)
    for label, (pose, pose_jc) in pinned.items():
        log(f"contforce, {label}, one core (pinned process): single {ms(pose)}, {ms(pose_jc)}")
    realtime = pinned_latency(args.single_reps, hoist_loops=True)
    for label, (pose, pose_jc) in realtime.items():
        log(f"contforce, {label}, cf.configure_realtime_cpu(1) (pinned, loops hoisted): single {ms(pose)}, "
            f"{ms(pose_jc)}")

    # plain SciPy shooting (DOP853 rtol 1e-10 + hybr), J and C by forward differences
    rod = scipy_rod()
    zero = np.zeros(3)

    def scipy_solve(tau, force, guess):
        """A warm-started solve (Levenberg-Marquardt: hybr can wander into shapes whose
        integration never ends from these starts); returns the tip and whether it met
        |r| <= 1e-9."""
        x = root(lambda x: rod.shoot(x, tau, force, zero)[12:], guess, method="lm", tol=1e-12,
                 options={"maxiter": 200}).x
        y = rod.shoot(x, tau, force, zero)
        return y[:3], np.abs(y[12:]).max() <= 1e-9

    t0 = time.perf_counter()
    for _ in range(args.scipy_reps):  # from the reference's tendon-balance guess
        p_sp, _, x_sp = rod.solve(TAU, force0)
    t_sp = (time.perf_counter() - t0) / args.scipy_reps
    log(f"SciPy solve: {t_sp:.2f} s")
    t0 = time.perf_counter()
    JC_sp = np.zeros((3, 7))
    sp_ok = 0
    for k in range(7):
        dt, df = np.zeros(4), np.zeros(3)
        (dt if k < 4 else df)[k if k < 4 else k - 4] = SCIPY_FD
        p_k, ok = scipy_solve(TAU + dt, force0 + df, x_sp)
        JC_sp[:, k], sp_ok = (p_k - p_sp) / SCIPY_FD, sp_ok + ok
    t_sp_fd = time.perf_counter() - t0
    log(f"SciPy J and C: {t_sp_fd:.2f} s")

    print(f"\ncontforce converged tip (192 steps): {p_ref} m")
    for label, _, _, _, _, _, _, p_k, _ in measured:
        print(f"contforce, {label}: |dp| = {np.linalg.norm(p_k - p_ref):.1e} m")
    print(f"SciPy: |dp| = {np.linalg.norm(p_sp - p_ref):.1e} m")
    print(f"SciPy forward differences: {sp_ok} of 7 perturbed solves converged to |r| <= 1e-9")
    print(f"SciPy forward-difference J, C vs contforce's exact ones: max |diff| = "
          f"{np.abs(JC_sp - JC_cf).max():.1e} (largest entry {np.abs(JC_cf).max():.2g})")
    rows = []
    if args.peer:
        counts = (25, 50, 100, 200, 400)
        with tempfile.TemporaryDirectory() as tmp:
            exes = build_peer(args.peer.resolve(), Path(tmp), counts)
            print("\n| peer RK4 points | tip vs contforce converged, their tolerance (|r|² ≤ 1e-12) "
                  "| tightened (|r|² ≤ 1e-20) | solve time (their tolerance) |")
            print("|---|---|---|---|")
            for c in counts:
                p_c, t_c, _, _ = run_peer(exes[c], args.reps, TAU, force0)
                p_t = run_peer(exes[c], 1, TAU, force0, sos_tol=1e-20)[0]
                print(f"| {c} | {np.linalg.norm(p_c - p_ref):.2e} m | {np.linalg.norm(p_t - p_ref):.2e} m "
                      f"| {t_c * 1e3:.2f} ms |", flush=True)
            _, t_pe, t_pe_fd, JC_pe = run_peer(exes[100], args.reps, TAU, force0)
            print(f"\npeer (100 points) forward-difference J, C vs contforce's exact ones: max |diff| = "
                  f"{np.abs(JC_pe - JC_cf).max():.1e} (largest entry {np.abs(JC_cf).max():.2g})")
            rows.append(("C++ peer (Eigen, RK4 100 points, LM from zero)", t_pe, t_pe + t_pe_fd))
    rows.append(("plain SciPy (DOP853 rtol 1e-10; hybr, then warm-started LM)", t_sp, t_sp + t_sp_fd))
    for label, _, t_pose, t_pose_jc, b_pose, b_jc, err, _, _ in measured:
        rows.append((f"contforce ({label}), one jitted call", np.median(t_pose), np.median(t_pose_jc)))
        rows.append((f"contforce ({label}), one jitted call, process pinned to one core",
                     np.median(pinned[label][0]), np.median(pinned[label][1])))
        rows.append((f"contforce ({label}), one jitted call, cf.configure_realtime_cpu(1)",
                     np.median(realtime[label][0]), np.median(realtime[label][1])))
        rows.append((f"contforce ({label}), vmap over {n} points, per point (max error {err:.0e} m)", b_pose, b_jc))
    print("\n| | tip pose | pose + J + C |")
    print("|---|---|---|")
    for name, a, b in rows:
        print(f"| {name} | {a * 1e3:.3f} ms | {b * 1e3:.3f} ms |")
    for label, _, _, t_pose_jc, b_pose, b_jc, _, _, _ in measured:
        if args.peer:
            print(f"\n{label}: ratios, peer / contforce batched: tip pose {t_pe / b_pose:.1f}x (target 20x), "
                  f"pose + J + C {(t_pe + t_pe_fd) / b_jc:.1f}x (target 40x); "
                  f"single linearisation {ms(t_pose_jc)}, pinned to one core {ms(pinned[label][1])}, "
                  f"configure_realtime_cpu(1) {ms(realtime[label][1])} (target 1 ms)")
        print(f"{label}: ratios, SciPy / contforce batched: tip pose {t_sp / b_pose:.0f}x, "
              f"pose + J + C {(t_sp + t_sp_fd) / b_jc:.0f}x")


if __name__ == "__main__":
    main()
