"""An independent peer of vibromap's implicit scheme, written the way a user would in numba:
one instance, f64, plain loops, the column problems solved by projected Gauss-Seidel with an
early exit (not vibromap's active-set method). Same model and the same scheme (semi-implicit
body, one trial pass of the feed at the previous step's reaction, a second pass at the corrected
trough where the trial moves it by more than the skip tolerance), the paper's contact law, the
motor drive, a constant operating point.

It takes its constants and initial state from the JSON that `tests/cpu_lanes.rs::peer_constants`
writes (so both integrate the same conveyor), checks the state it reaches after 1000 steps
against vibromap's, then times steps of one instance on one core.

    python peer.py consts.json [seconds] [relative PGS tolerance, default 1e-9]
"""

import json
import math
import sys
import time

import numpy as np
from numba import njit

PGS_SWEEPS = 200
PGS_TOL = float(sys.argv[3]) if len(sys.argv) > 3 else 1e-9  # relative: |Δx|·diag ≤ PGS_TOL · (largest |rhs| and |bound|·diag)
RATE_TOL = 1e-9


@njit(cache=True, fastmath=False)
def pgs(diag, rhs, lo, hi, x, n):
    """min ½xᵀAx − bᵀx, lo ≤ x ≤ hi, A tridiagonal with diag and −1 off the diagonal."""
    fixed = True
    for j in range(n):
        if lo[j] != hi[j]:
            fixed = False
    if fixed:
        for j in range(n):
            x[j] = lo[j]
        return
    scale = 0.0
    for j in range(n):
        scale = max(scale, abs(rhs[j]))
        if math.isfinite(lo[j]):
            scale = max(scale, abs(lo[j]) * diag[j])
        if math.isfinite(hi[j]):
            scale = max(scale, abs(hi[j]) * diag[j])
    tol = PGS_TOL * scale
    for j in range(n):
        x[j] = min(max(x[j], lo[j]), hi[j])
    for _ in range(PGS_SWEEPS):
        largest = 0.0
        for j in range(n):
            r = diag[j] * x[j] - rhs[j]
            if j > 0:
                r -= x[j - 1]
            if j + 1 < n:
                r -= x[j + 1]
            new = min(max(x[j] - r / diag[j], lo[j]), hi[j])
            largest = max(largest, abs(new - x[j]) * diag[j])
            x[j] = new
        if largest <= tol:
            break


@njit(cache=True)
def body_acc(c, q, v, omega, sn, cs, reaction, out):
    # c: [M, me, J_rot, J_body, kx, ky, bx, by, l1, l2, h, m1, m2, kf1, kf2, bf1, bf2, c1, s1, c2, s2, Tb, sb]
    M, me, Jr, Jb, kx, ky, bx, by, l1, l2, h = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10]
    m1, m2, kf1, kf2, bf1, bf2, c1, s1, c2, s2, Tb, sb = (
        c[11], c[12], c[13], c[14], c[15], c[16], c[17], c[18], c[19], c[20], c[21], c[22])
    fx = 2 * kx * (q[0] + h * q[2]) + 2 * bx * (v[0] + h * v[2])
    fl = ky * (q[1] + l1 * q[2]) + by * (v[1] + l1 * v[2])
    fr = ky * (q[1] - l2 * q[2]) + by * (v[1] - l2 * v[2])
    cu = me * v[3] * v[3]
    gx = -fx - cu * cs + reaction[0]
    gy = -(fl + fr) + cu * sn + reaction[1]
    ga = -fx * h - fl * l1 + fr * l2 + reaction[2]
    g1 = -kf1 * q[4] - bf1 * v[4]
    g2 = -kf2 * q[5] - bf2 * v[5]
    slip = omega - v[3]
    bo = sb * omega
    den = bo * bo + slip * slip
    torque = 0.0 if den <= 0 else 2 * Tb * slip * bo / den
    a11 = M - m1 * c1 * c1 - m2 * c2 * c2
    a12 = -m1 * c1 * s1 - m2 * c2 * s2
    a22 = M - m1 * s1 * s1 - m2 * s2 * s2
    r1 = gx - c1 * g1 - c2 * g2
    r2 = gy - s1 * g1 - s2 * g2
    g = me / Jr
    a11 -= g * me * sn * sn
    a12 -= g * me * sn * cs
    a22 -= g * me * cs * cs
    r1 -= g * sn * torque
    r2 -= g * cs * torque
    det = a11 * a22 - a12 * a12
    xdd = (r1 * a22 - r2 * a12) / det
    ydd = (a11 * r2 - a12 * r1) / det
    out[0] = xdd
    out[1] = ydd
    out[2] = ga / Jb
    out[3] = (torque - me * (sn * xdd + cs * ydd)) / Jr
    out[4] = g1 / m1 - (c1 * xdd + s1 * ydd)
    out[5] = g2 / m2 - (c2 * xdd + s2 * ydd)


@njit(cache=True)
def feed_pass(f, arms, ncol, n, eta, eta_dot, xi_dot, ty, talpha, tvy, tvalpha, tvx, dt,
              normal, tang, diag, rhs, lo, hi, x):
    # f: [m, k_s, R², μ, g, h_trough]
    m, ks, r2, mu, grav, ht = f[0], f[1], f[2], f[3], f[4], f[5]
    mdt = m / dt
    gdt = grav * dt
    sxd = tvx - ht * tvalpha
    rx = 0.0
    ry = 0.0
    ra = 0.0
    for k in range(ncol):
        arm = arms[k]
        se = ty + arm * talpha
        sed = tvy + arm * tvalpha
        b = k * n
        for j in range(n):
            if j == 0:
                be, bf = se, sed
            else:
                be, bf = eta[b + j - 1], eta_dot[b + j - 1] - gdt
            delta = be - eta[b + j]
            cfree = bf - (eta_dot[b + j] - gdt)
            el = ks * delta if delta > 0 else 0.0
            rhs[j] = cfree * mdt
            lo[j] = r2 * el if delta > 0 else 0.0
            hi[j] = el
            x[j] = normal[b + j]
        pgs(diag, rhs, lo, hi, x, n)
        for j in range(n):
            normal[b + j] = x[j]
        for j in range(n):
            below = sxd if j == 0 else xi_dot[b + j - 1]
            sf = xi_dot[b + j] - below
            bound = mu * normal[b + j]
            lo[j] = -bound
            hi[j] = bound
            rhs[j] = -sf * mdt
            x[j] = tang[b + j]
        pgs(diag, rhs, lo, hi, x, n)
        for j in range(n):
            tang[b + j] = x[j]
        rx -= tang[b]
        ry -= normal[b]
        ra += ht * tang[b] - arm * normal[b]
    return rx, ry, ra


@njit(cache=True)
def apply(f, ncol, n, eta, eta_dot, xi, xi_dot, normal, tang, dt):
    m, grav = f[0], f[4]
    for k in range(ncol):
        b = k * n
        for j in range(n):
            fa = normal[b + j + 1] if j + 1 < n else 0.0
            ta = tang[b + j + 1] if j + 1 < n else 0.0
            eta_dot[b + j] += dt * (-grav) + dt / m * (normal[b + j] - fa)
            xi_dot[b + j] += dt / m * (tang[b + j] - ta)
            eta[b + j] += eta_dot[b + j] * dt
            xi[b + j] += xi_dot[b + j] * dt


@njit(cache=True)
def run(c, f, arms, ncol, n, skip, omega, dt, steps, q, v, eta, eta_dot, xi, xi_dot, reaction):
    N = ncol * n
    normal = np.zeros(N)
    tang = np.zeros(N)
    n2 = np.zeros(N)
    t2 = np.zeros(N)
    diag = np.full(n, 2.0)
    diag[0] = 1.0
    rhs = np.zeros(n)
    lo = np.zeros(n)
    hi = np.zeros(n)
    x = np.zeros(n)
    rec = np.zeros(3)
    a = np.zeros(6)
    a2 = np.zeros(6)
    vsum = 0.0
    for _ in range(steps):
        sn = math.sin(q[3])
        cs = math.cos(q[3])
        body_acc(c, q, v, omega, sn, cs, reaction, a)
        pvy, pva, pvx = v[1] + a[1] * dt, v[2] + a[2] * dt, v[0] + a[0] * dt
        rx, ry, ra = feed_pass(f, arms, ncol, n, eta, eta_dot, xi_dot, q[1], q[2], pvy, pva, pvx,
                               dt, normal, tang, diag, rhs, lo, hi, x)
        rec[0], rec[1], rec[2] = rx, ry, ra
        body_acc(c, q, v, omega, sn, cs, rec, a2)
        cvy, cva, cvx = v[1] + a2[1] * dt, v[2] + a2[2] * dt, v[0] + a2[0] * dt
        change = abs(cvx - pvx - f[5] * (cva - pva))
        for k in range(ncol):
            change = max(change, abs(cvy - pvy + arms[k] * (cva - pva)))
        if change <= skip:
            apply(f, ncol, n, eta, eta_dot, xi, xi_dot, normal, tang, dt)
            reaction[0], reaction[1], reaction[2] = rx, ry, ra
        else:
            n2[:] = normal
            t2[:] = tang
            rx, ry, ra = feed_pass(f, arms, ncol, n, eta, eta_dot, xi_dot, q[1], q[2], cvy, cva,
                                   cvx, dt, n2, t2, diag, rhs, lo, hi, x)
            apply(f, ncol, n, eta, eta_dot, xi, xi_dot, n2, t2, dt)
            reaction[0], reaction[1], reaction[2] = rx, ry, ra
        body_acc(c, q, v, omega, sn, cs, reaction, a)
        for i in range(6):
            v[i] += a[i] * dt
            q[i] += v[i] * dt
        if q[3] >= 2 * math.pi:
            q[3] -= 2 * math.pi
        elif q[3] < 0:
            q[3] += 2 * math.pi
        vs = 0.0
        for i in range(N):
            vs += xi_dot[i]
        vsum += vs / N
    return vsum / max(steps, 1)


def load(path):
    j = json.load(open(path))
    b, e, m, fd = j["body"], j["elim"], j["motor"], j["feed"]
    c = np.array([b["total_mass"], b["unbalance"], b["rotor_inertia"], b["body_inertia"], b["k_x"],
                  b["k_y"], b["b_x"], b["b_y"], b["l1"], b["l2"], b["hitch"], e["m1"], e["m2"],
                  e["k_f1"], e["k_f2"], e["b_f1"], e["b_f2"], e["c1"], e["s1"], e["c2"], e["s2"],
                  m["breakover_torque"], m["breakover_slip"]])
    f = np.array([fd["layer_mass"], fd["stiffness"], fd["restitution_sq"], fd["friction"],
                  fd["gravity"], fd["trough_height"]])
    return j, c, f, np.array(fd["arms"]), fd["columns"], fd["layers"]


def state(s):
    return [np.array(s[k], dtype=np.float64) for k in
            ("q", "v", "eta", "eta_dot", "xi", "xi_dot", "reaction")]


def main():
    path = sys.argv[1]
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
    j, c, f, arms, ncol, n = load(path)
    dt, omega, skip = j["dt"], j["omega"], j["skip_tolerance"]
    # Agreement with vibromap after 1000 steps from the same warm start (also compiles).
    s = state(j["initial"])
    run(c, f, arms, ncol, n, skip, omega, dt, 1000, *s)
    ref = state(j["after_1000"])
    worst = 0.0
    for name, a, r in zip(("q", "v", "eta", "eta_dot", "xi", "xi_dot"), s, ref):
        scale = max(np.abs(r).max(), 1e-12)
        worst = max(worst, np.abs(a - r).max() / scale)
    print(json.dumps({"check_steps": 1000, "largest_relative_difference": worst}))
    # Timing: one instance, one core, from the warm start; the best of three runs.
    best = 0.0
    steps = 20000
    for _ in range(3):
        s = state(j["initial"])
        t = time.perf_counter()
        run(c, f, arms, ncol, n, skip, omega, dt, steps, *s)
        wall = time.perf_counter() - t
        if wall < seconds / 3:
            steps = int(steps * (seconds / 3) / max(wall, 1e-3))
            s = state(j["initial"])
            t = time.perf_counter()
            run(c, f, arms, ncol, n, skip, omega, dt, steps, *s)
            wall = time.perf_counter() - t
        best = max(best, steps / wall)
    print(json.dumps({"peer": "numba", "numba": __import__("numba").__version__,
                      "pgs_tolerance": PGS_TOL, "steps": steps, "instance_steps_per_s": best}))


if __name__ == "__main__":
    main()
