/* One agent's decision up to the QP, compiled: rlorca.decision.decide's float path in C.
 *
 * The same computation, in the same order, as the plain-float code of rlorca.decision.decide
 * (neighbour selection, ORCA half-planes, observations through Policy.preprocess, the MLP,
 * the combination, the action box, the linearisation and the constraint rows), and the QP
 * when it is feasible, by exact enumeration as rlorca.safety.filter_batch does; infeasible
 * ones go back to Python, to piqp's soft QP. A test holds the two paths to the same answers. It exists for
 * speed only: an agent process decides 20 times a second, and numpy's per-call cost on
 * arrays of ten entries dominates the Python path.
 *
 * decide_core(state[4], velocity[2], goal[2], nbr_pos[M*2], nbr_vel[M*2], params[P],
 *             layers[L+1] (int64: layer widths, 8 ... 2), theta[n], inv_scale[8],
 *             out[16 + 7 K] (written), chosen[K] (int64, written)) -> k, the neighbours used.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

enum {
    P_MAX_NBRS, P_RANGE, P_RADIUS, P_TAU, P_TAU_STANDING, P_STANDING_SPEED, P_STANDING_SHARE,
    P_ALPHA, P_BETA, P_GOAL_CLIP, P_LF, P_LR, P_VMAX, P_VMIN, P_STEER, P_ACCEL, P_DT, P_FLOOR,
    P_METHOD_RL, P_BACKING, P_TOP_SPEED, P_STEER_WEIGHT, P_WEIGHT_RANGE, P_COUNT
};
enum { O_COMB_D, O_COMB_A, O_AIM_D, O_AIM_A, O_U_D, O_U_A, O_LO_A, O_HI_A, O_UNSAFE, O_QP, O_QP_D, O_QP_A,
       O_WEIGHT, O_HEADER = 16 };

#define MIN_DISTANCE 1e-3
#define MIN_SPEED 1e-9
#define FEASIBILITY_TOL 1e-9
#define MAX_WIDTH 64
#define MAX_K 256

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* rlorca.orca.orca_line */
static void orca_line(double px, double py, double vx, double vy, double radius, double qx, double qy,
                      double qvx, double qvy, double q_radius, double tau, double dt, double share,
                      double *line) {
    double rx = qx - px, ry = qy - py, rvx = vx - qvx, rvy = vy - qvy;
    double comb = radius + q_radius, comb_sq = comb * comb;
    double dist_sq = rx * rx + ry * ry;
    int colliding = dist_sq <= comb_sq;
    double inv_tau = colliding ? 1.0 / dt : 1.0 / tau;
    double wx = rvx - inv_tau * rx, wy = rvy - inv_tau * ry;
    double w_sq = wx * wx + wy * wy, dot1 = wx * rx + wy * ry;
    if (colliding || (dot1 < 0.0 && dot1 * dot1 > comb_sq * w_sq)) {
        double w_len = sqrt(w_sq), ux, uy;
        if (w_len > 0.0) {
            ux = wx / w_len;
            uy = wy / w_len;
        } else {
            double norm = sqrt(dist_sq);
            if (norm > 0.0) {
                ux = -rx / norm;
                uy = -ry / norm;
            } else {
                ux = 1.0;
                uy = 0.0;
            }
        }
        double grow = comb * inv_tau - w_len;
        line[0] = vx + share * grow * ux;
        line[1] = vy + share * grow * uy;
        line[2] = uy;
        line[3] = -ux;
        return;
    }
    double leg = sqrt(dist_sq - comb_sq), dx, dy;
    if (rx * wy - ry * wx > 0.0) {
        dx = (rx * leg - ry * comb) / dist_sq;
        dy = (rx * comb + ry * leg) / dist_sq;
    } else {
        dx = -(rx * leg + ry * comb) / dist_sq;
        dy = -(-rx * comb + ry * leg) / dist_sq;
    }
    double dot2 = rvx * dx + rvy * dy;
    line[0] = vx + share * (dot2 * dx - rvx);
    line[1] = vy + share * (dot2 * dy - rvy);
    line[2] = dx;
    line[3] = dy;
}

/* rlorca.combine.pseudo_distance_one */
static double pseudo_distance(double px, double py, double vx, double vy, double beta) {
    double speed = hypot(vx, vy);
    if (speed <= MIN_SPEED) return hypot(px, py);
    double along = (px * vx + py * vy) / speed;
    if (along < 0.0) return hypot(px, py);
    double across = (px * vy - py * vx) / speed;
    return hypot(across, exp(-beta * speed) * along);
}

/* rlorca.bicycle.linearise_one: A row-major into a[4], b into b[2] */
static void linearise(double psi, double speed, double steer, double accel, const double *p, double *a, double *b) {
    double dt = p[P_DT], v_min = p[P_VMIN], v_max = p[P_VMAX], l_r = p[P_LR];
    steer = clampd(steer, -p[P_STEER], p[P_STEER]);
    accel = clampd(accel, -p[P_ACCEL], p[P_ACCEL]);
    speed = clampd(speed, v_min, v_max);
    double ratio = l_r / (p[P_LF] + l_r);
    double beta = atan(ratio * tan(steer));
    double sin_d = sin(steer), cos_d = cos(steer);
    double dbeta = ratio / (cos_d * cos_d + ratio * ratio * sin_d * sin_d);
    double ramp_end = speed + accel * dt, dist, ddist;
    if (ramp_end > v_max || ramp_end < v_min) {
        double bound = ramp_end > v_max ? v_max : v_min;
        double t_star = (bound - speed) / accel;
        dist = 0.5 * (speed + bound) * t_star + bound * (dt - t_star);
        ddist = (bound - speed) * (bound - speed) / (2.0 * accel * accel);
    } else {
        dist = speed * dt + 0.5 * accel * dt * dt;
        ddist = 0.5 * dt * dt;
    }
    double sin_b = sin(beta), cos_b = cos(beta);
    double half = 0.5 * dist * sin_b / l_r;
    double half_a = 0.5 * ddist * sin_b / l_r;
    double half_d = 0.5 * dist * cos_b * dbeta / l_r;
    double sinc, dsinc;
    if (fabs(half) < 1e-3) {
        sinc = 1.0 - half * half / 6.0;
        dsinc = -half / 3.0 + half * half * half / 30.0;
    } else {
        sinc = sin(half) / half;
        dsinc = (half * cos(half) - sin(half)) / (half * half);
    }
    double chord = dist * sinc, chord_a = ddist * sinc + dist * dsinc * half_a, chord_d = dist * dsinc * half_d;
    double theta = psi + beta + half, ux = cos(theta), uy = sin(theta);
    double turn_d = chord * (dbeta + half_d), turn_a = chord * half_a;
    a[0] = (chord_d * ux - turn_d * uy) / dt;
    a[2] = (chord_d * uy + turn_d * ux) / dt;
    a[1] = (chord_a * ux - turn_a * uy) / dt;
    a[3] = (chord_a * uy + turn_a * ux) / dt;
    double vel_x = chord * ux / dt, vel_y = chord * uy / dt;
    b[0] = vel_x - a[0] * steer - a[1] * accel;
    b[1] = vel_y - a[2] * steer - a[3] * accel;
}

/* The QP of rlorca.safety, exactly, when it is feasible: with two unknowns its solution is
 * the aim, the aim's projection onto one boundary, or a crossing of two (rows or box
 * edges); the nearest feasible candidate wins (rlorca.safety.filter_batch does the same in
 * numpy). The steering weight w is taken as rlorca.safety does: the plain problem in
 * (sqrt(w) u_steer, u_accel). Returns 0 when no candidate is feasible: the constraints are
 * infeasible and the caller's soft QP (piqp) decides. */
static int qp_enumerate(const double *G, const double *h, int k, double lo_a, double hi_a, double aim_d,
                        double aim_a, double weight, double *best) {
    double g0[MAX_K + 4], g1[MAX_K + 4], hh[MAX_K + 4];
    double kw = weight != 1.0 ? sqrt(weight) : 1.0;
    int n = 0;
    for (int j = 0; j < k; ++j, ++n) {
        g0[n] = weight != 1.0 ? G[2 * j] / kw : G[2 * j];
        g1[n] = G[2 * j + 1];
        hh[n] = h[j];
    }
    if (weight != 1.0) aim_d = aim_d * kw;
    const double box[4][3] = {{1.0, 0.0, -kw}, {-1.0, 0.0, -kw}, {0.0, 1.0, lo_a}, {0.0, -1.0, -hi_a}};
    for (int j = 0; j < 4; ++j, ++n) {
        g0[n] = box[j][0];
        g1[n] = box[j][1];
        hh[n] = box[j][2];
    }
    double best_d = INFINITY;
    int found = 0;
#define TRY(cx, cy)                                                                  \
    do {                                                                             \
        double _x = (cx), _y = (cy), _dd = (_x - aim_d) * (_x - aim_d) + (_y - aim_a) * (_y - aim_a); \
        if (_dd < best_d) {                                                          \
            int _ok = 1;                                                             \
            for (int _r = 0; _r < n && _ok; ++_r)                                    \
                _ok = g0[_r] * _x + g1[_r] * _y - hh[_r] >= -FEASIBILITY_TOL;        \
            if (_ok) {                                                               \
                best_d = _dd;                                                        \
                best[0] = _x;                                                        \
                best[1] = _y;                                                        \
                found = 1;                                                           \
            }                                                                        \
        }                                                                            \
    } while (0)
    TRY(aim_d, aim_a);
    for (int a = 0; a < n; ++a) {
        double norm = g0[a] * g0[a] + g1[a] * g1[a];
        if (norm > 1e-12) {
            double st = (hh[a] - g0[a] * aim_d - g1[a] * aim_a) / norm;
            TRY(aim_d + st * g0[a], aim_a + st * g1[a]);
        }
        for (int b = a + 1; b < n; ++b) {
            double det = g0[a] * g1[b] - g1[a] * g0[b];
            if (fabs(det) > 1e-12) TRY((hh[a] * g1[b] - g1[a] * hh[b]) / det, (g0[a] * hh[b] - hh[a] * g0[b]) / det);
        }
    }
#undef TRY
    if (found) {
        best[0] = clampd(best[0], -kw, kw);
        if (weight != 1.0) best[0] = clampd(best[0] / kw, -1.0, 1.0);
        best[1] = clampd(best[1], lo_a, hi_a);
    }
    return found;
}

typedef struct {
    double d;
    int64_t i;
} Near;

static int near_cmp(const void *x, const void *y) {
    const Near *a = x, *b = y;
    if (a->d < b->d) return -1;
    if (a->d > b->d) return 1;
    return a->i < b->i ? -1 : (a->i > b->i);
}

static PyObject *decide_core(PyObject *self, PyObject *args) {
    Py_buffer bs, bv, bg, bp, bw, bpar, bl, bt, bsc, bo, bc;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*w*w*", &bs, &bv, &bg, &bp, &bw, &bpar, &bl, &bt, &bsc, &bo, &bc))
        return NULL;
    PyObject *result = NULL;
    const double *state = bs.buf, *vel = bv.buf, *goal = bg.buf, *npos = bp.buf, *nvel = bw.buf;
    const double *p = bpar.buf, *theta = bt.buf, *inv = bsc.buf;
    const int64_t *widths = bl.buf;
    double *out = bo.buf;
    int64_t *chosen = bc.buf;
    Py_ssize_t m = bp.len / (Py_ssize_t)(2 * sizeof(double));
    Py_ssize_t n_layers = bl.len / (Py_ssize_t)sizeof(int64_t) - 1;
    int k_max = (int)p[P_MAX_NBRS];
    if (bpar.len < (Py_ssize_t)(P_COUNT * sizeof(double)) || n_layers < 1 || k_max > MAX_K || k_max < 1 ||
        bc.len < (Py_ssize_t)(k_max * sizeof(int64_t)) || bo.len < (Py_ssize_t)((O_HEADER + 7 * k_max) * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "decide_core: buffers of the wrong size");
        goto done;
    }
    for (Py_ssize_t l = 0; l <= n_layers; ++l) {
        if (widths[l] < 1 || widths[l] > MAX_WIDTH) {
            PyErr_SetString(PyExc_ValueError, "decide_core: layer width out of range");
            goto done;
        }
    }
    double x = state[0], y = state[1], psi = state[2], speed = state[3];
    double vx = vel[0], vy = vel[1], gx = goal[0], gy = goal[1];

    /* rlorca.neighbours.nearest_within */
    Near *near = PyMem_Malloc((m > 0 ? m : 1) * sizeof(Near));
    if (!near) {
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t inside = 0;
    double limit = p[P_RANGE] * p[P_RANGE];
    for (Py_ssize_t j = 0; j < m; ++j) {
        double dx = npos[2 * j] - x, dy = npos[2 * j + 1] - y, d = dx * dx + dy * dy;
        if (d < limit) {
            near[inside].d = d;
            near[inside].i = j;
            ++inside;
        }
    }
    qsort(near, inside, sizeof(Near), near_cmp);
    int k = inside < k_max ? (int)inside : k_max;
    for (int j = 0; j < k; ++j) chosen[j] = near[j].i;
    PyMem_Free(near);

    /* The action box (bicycle.accel_bounds with its floor). */
    double scale_d = p[P_STEER], scale_a = p[P_ACCEL];
    double speed_c = clampd(speed, p[P_VMIN], p[P_VMAX]);
    double a_lo = clampd((p[P_FLOOR] - speed_c) / p[P_DT], -p[P_ACCEL], p[P_ACCEL]);
    double a_hi = fmin(p[P_ACCEL], (p[P_TOP_SPEED] - speed_c) / p[P_DT]);  /* rlorca.decision.approach_speed */
    if (a_hi < a_lo) a_hi = a_lo;
    double lo_a = a_lo / scale_a, hi_a = a_hi / scale_a;

    /* ORCA half-planes. */
    double *lines = out + O_HEADER, *G = lines + 4 * k_max, *h = G + 2 * k_max;
    int method_rl = p[P_METHOD_RL] != 0.0;
    double standing_sq = p[P_STANDING_SPEED] * p[P_STANDING_SPEED];
    if (!method_rl) {
        for (int j = 0; j < k; ++j) {
            const double *q = npos + 2 * chosen[j], *qv = nvel + 2 * chosen[j];
            int standing = qv[0] * qv[0] + qv[1] * qv[1] < standing_sq;
            orca_line(x, y, vx, vy, p[P_RADIUS], q[0], q[1], qv[0], qv[1], p[P_RADIUS],
                      standing ? p[P_TAU_STANDING] : p[P_TAU], p[P_DT], standing ? p[P_STANDING_SHARE] : 0.5,
                      lines + 4 * j);
        }
    }

    /* Network inputs (observation table through Policy.preprocess), per neighbour. */
    double c = cos(psi), s = sin(psi);
    double gdx = gx - x, gdy = gy - y;
    double gdist = hypot(gdx, gdy), clip = p[P_GOAL_CLIP];
    double shrink = clip / (gdist > clip ? gdist : clip);
    double own[4] = {(c * gdx + s * gdy) * shrink * inv[0], (-s * gdx + c * gdy) * shrink * inv[1],
                     (c * vx + s * vy) * inv[2], (-s * vx + c * vy) * inv[3]};
    int rows = k > 0 ? k : 1;
    double log_w[MAX_K], act_d[MAX_K], act_a[MAX_K];
    for (int j = 0; j < rows; ++j) {
        double qx, qy, qvx, qvy;
        if (k > 0) {
            qx = npos[2 * chosen[j]];
            qy = npos[2 * chosen[j] + 1];
            qvx = nvel[2 * chosen[j]];
            qvy = nvel[2 * chosen[j] + 1];
        } else { /* the absent neighbour: at rest, straight behind */
            qx = x - p[P_RANGE] * c;
            qy = y - p[P_RANGE] * s;
            qvx = qvy = 0.0;
        }
        double rx = qx - x, ry = qy - y;
        double in[MAX_WIDTH], hid[MAX_WIDTH];
        in[0] = own[0], in[1] = own[1], in[2] = own[2], in[3] = own[3];
        in[4] = (c * rx + s * ry) * inv[4];
        in[5] = (-s * rx + c * ry) * inv[5];
        in[6] = (c * qvx + s * qvy) * inv[6];
        in[7] = (-s * qvx + c * qvy) * inv[7];
        const double *w = theta;
        for (Py_ssize_t l = 0; l < n_layers; ++l) {
            int n_in = (int)widths[l], n_out = (int)widths[l + 1];
            const double *bias = w + n_in * n_out;
            for (int o = 0; o < n_out; ++o) {
                double acc = 0.0;
                for (int i = 0; i < n_in; ++i) acc += in[i] * w[i * n_out + o];
                hid[o] = tanh(acc + bias[o]);
            }
            memcpy(in, hid, n_out * sizeof(double));
            w = bias + n_out;
        }
        act_d[j] = in[0];
        act_a[j] = in[1];
        double d = pseudo_distance(-rx, -ry, qvx, qvy, p[P_BETA]);
        if (!(d > MIN_DISTANCE)) d = MIN_DISTANCE;
        log_w[j] = -p[P_ALPHA] * d - log(d);
    }
    /* rlorca.combine.combination_weights_one, and the weighted sum. */
    double top = log_w[0];
    for (int j = 1; j < rows; ++j) top = log_w[j] > top ? log_w[j] : top;
    double total = 0.0, wts[MAX_K];
    for (int j = 0; j < rows; ++j) {
        wts[j] = exp(log_w[j] - top);
        total += wts[j];
    }
    double u_d = 0.0, u_a = 0.0;
    for (int j = 0; j < rows; ++j) {
        double wj = wts[j] / total;
        u_d += wj * act_d[j];
        u_a += wj * act_a[j];
    }
    out[O_COMB_D] = u_d;
    out[O_COMB_A] = u_a;
    if (p[P_BACKING] != 0.0) { /* rlorca.recovery.back_off_target */
        double side = -s * gdx + c * gdy;
        u_d = side > 0.0 ? -1.0 : 1.0;
        u_a = -1.0;
    }
    out[O_AIM_D] = u_d;
    out[O_AIM_A] = u_a;
    u_d = clampd(u_d, -1.0, 1.0);
    u_a = clampd(u_a, lo_a, hi_a);
    out[O_U_D] = u_d;
    out[O_U_A] = u_a;
    out[O_LO_A] = lo_a;
    out[O_HI_A] = hi_a;
    out[O_UNSAFE] = 0.0;

    if (!method_rl && k > 0) { /* rows n.(A u + b) >= n.p of paper eq. (cons) */
        double a[4], b[2];
        linearise(psi, speed, u_d * scale_d, u_a * scale_a, p, a, b);
        double a11 = a[0] * scale_d, a21 = a[2] * scale_d, a12 = a[1] * scale_a, a22 = a[3] * scale_a;
        for (int j = 0; j < k; ++j) {
            const double *ln = lines + 4 * j;
            double nx = -ln[3], ny = ln[2];
            double g1 = nx * a11 + ny * a21, g2 = nx * a12 + ny * a22;
            double hh = nx * (ln[0] - b[0]) + ny * (ln[1] - b[1]);
            G[2 * j] = g1;
            G[2 * j + 1] = g2;
            h[j] = hh;
            if (g1 * u_d + g2 * u_a - hh < -FEASIBILITY_TOL) out[O_UNSAFE] = 1.0;
        }
    }
    out[O_QP] = 0.0;
    if (out[O_UNSAFE] != 0.0) {
        /* rlorca.decision.qp_steer_weight; out[O_WEIGHT] also serves the soft QP in Python */
        double weight = p[P_BACKING] != 0.0 ? 1.0 : p[P_STEER_WEIGHT];
        if (weight != 1.0) {
            double reach_sq = p[P_WEIGHT_RANGE] * p[P_WEIGHT_RANGE];
            for (int j = 0; j < k; ++j) {
                const double *q = npos + 2 * chosen[j], *qv = nvel + 2 * chosen[j];
                double dx = q[0] - x, dy = q[1] - y;
                if (qv[0] * qv[0] + qv[1] * qv[1] < standing_sq && dx * dx + dy * dy < reach_sq) {
                    weight = 1.0;
                    break;
                }
            }
        }
        out[O_WEIGHT] = weight;
        double best[2];
        int found = qp_enumerate(G, h, k, lo_a, hi_a, out[O_AIM_D], out[O_AIM_A], weight, best);
        out[O_QP] = found ? 1.0 : 2.0;
        if (found) {
            out[O_QP_D] = best[0];
            out[O_QP_A] = best[1];
        }
    }
    result = PyLong_FromLong(k);
done:
    PyBuffer_Release(&bs);
    PyBuffer_Release(&bv);
    PyBuffer_Release(&bg);
    PyBuffer_Release(&bp);
    PyBuffer_Release(&bw);
    PyBuffer_Release(&bpar);
    PyBuffer_Release(&bl);
    PyBuffer_Release(&bt);
    PyBuffer_Release(&bsc);
    PyBuffer_Release(&bo);
    PyBuffer_Release(&bc);
    return result;
}

static PyMethodDef methods[] = {
    {"decide_core", decide_core, METH_VARARGS, "One agent's decision up to the QP (see rlorca/_kernel.c)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "rlorca._kernel", NULL, -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
