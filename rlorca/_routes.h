/* One agent's route step, for rlorca/_kernel.c: the compiled twin of the loop body of
 * rlorca.routes.RouteFollower.targets (advance, then the sight test, then the aim), the same
 * arithmetic in the same order. Included after the obstacle distances (edges_segment_clearance,
 * edges_signed_distance) it uses. */

#ifndef RLORCA_ROUTES_H
#define RLORCA_ROUTES_H

#define ROUTE_SLACK 1e-9 /* [m] rounding allowed in a clearance test (rlorca.routes._SLACK) */

/* Python's max(a, b) and min(a, b) of two floats: the first unless the second is larger
 * (smaller). */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* route_step(edges, owner, route, state, out, i, x, y, radius, clearance, check) -> lost.
 *
 * Agent i at (x, y), of radius [m], follows route (W, 3): each waypoint x, y and the route's
 * length left from it. state (N, 4) is the follower's, updated in place: per agent the waypoint
 * aimed at (index, a whole number), where it was last seen from (tested x, y) and how far the
 * agent may move from there and still see it (margin). rlorca.routes.advance moves index on
 * (and resets margin where it did); then, where check is true, the sight test of
 * RouteFollower._sees (skipped while the agent is within margin of tested). Lost sight:
 * returns True and writes no target (the caller plans again and aims). Otherwise writes
 * RouteFollower._aim's target into out[i] (N, 2) and returns False. */
static PyObject *route_step(PyObject *self, PyObject *args) {
    Py_buffer b_e, b_o, b_r, b_s, b_out;
    Py_ssize_t i;
    double px, py, radius, clearance;
    int check;
    if (!PyArg_ParseTuple(args, "y*y*y*w*w*nddddp:route_step", &b_e, &b_o, &b_r, &b_s, &b_out, &i, &px, &py, &radius,
                          &clearance, &check))
        return NULL;
    const double *e = b_e.buf, *r = b_r.buf;
    const int64_t *owner = b_o.buf;
    double *state = (double *)b_s.buf + 4 * i, *out = b_out.buf;
    Py_ssize_t n_edges = b_e.len / (Py_ssize_t)(4 * sizeof(double));
    Py_ssize_t last = b_r.len / (Py_ssize_t)(3 * sizeof(double)) - 1;
#define ROUTE_X(k) r[3 * (k)]
#define ROUTE_Y(k) r[3 * (k) + 1]

    /* advance: past each waypoint reached or passed with the next one in sight. */
    Py_ssize_t k = (Py_ssize_t)state[0], before = k;
    int have_distance = 0;
    double distance = 0.0;
    while (k < last) {
        double hx = ROUTE_X(k), hy = ROUTE_Y(k), ax = ROUTE_X(k + 1), ay = ROUTE_Y(k + 1);
        double tx = px - hx, ty = py - hy;
        int reached = sqrt(tx * tx + ty * ty) <= radius;
        int passed = tx * (ax - hx) + ty * (ay - hy) > 0.0;
        if (!(reached || passed)) break;
        if (!have_distance) {
            distance = n_edges ? edges_signed_distance(e, owner, n_edges, px, py) : INFINITY;
            have_distance = 1;
        }
        double need = passed ? py_max(radius, py_min(radius + clearance, distance)) : py_min(radius, distance);
        double seen = n_edges ? edges_segment_clearance(e, n_edges, px, py, ax, ay) : INFINITY;
        if (!(seen >= need - ROUTE_SLACK)) break;
        k += 1;
    }
    state[0] = (double)k;
    if (k != before) state[3] = -1.0;

    /* The sight test of the waypoint aimed at, skipped while it cannot have been lost. */
    int lost = 0;
    if (check) {
        double tx = px - state[1], ty = py - state[2];
        if (!(sqrt(tx * tx + ty * ty) < state[3])) {
            double wx = ROUTE_X(k), wy = ROUTE_Y(k);
            double seen = n_edges ? edges_segment_clearance(e, n_edges, px, py, wx, wy) : INFINITY;
            double need = radius;
            if (seen < radius) need = py_min(radius, n_edges ? edges_signed_distance(e, owner, n_edges, px, py) : INFINITY);
            state[1] = px;
            state[2] = py;
            state[3] = seen - radius;
            lost = !(seen >= need - ROUTE_SLACK);
        }
    }

    /* The aim: the waypoint's direction at the route's length left (the goal on the last leg). */
    if (!lost) {
        double wx = ROUTE_X(k), wy = ROUTE_Y(k);
        double tx = wx, ty = wy;
        if (k != last) {
            double dx = wx - px, dy = wy - py;
            double gap = sqrt(dx * dx + dy * dy);
            if (gap != 0.0) {
                double scale = (gap + r[3 * k + 2]) / gap;
                tx = px + dx * scale;
                ty = py + dy * scale;
            }
        }
        out[2 * i] = tx;
        out[2 * i + 1] = ty;
    }
#undef ROUTE_X
#undef ROUTE_Y
    PyBuffer_Release(&b_e);
    PyBuffer_Release(&b_o);
    PyBuffer_Release(&b_r);
    PyBuffer_Release(&b_s);
    PyBuffer_Release(&b_out);
    return PyBool_FromLong(lost);
}

#endif
