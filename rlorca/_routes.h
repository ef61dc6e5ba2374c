/* The agents' route step, for rlorca/_kernel.c: the compiled twin of the loop body of
 * rlorca.routes.RouteFollower.targets_reference (advance, then the sight test, then the aim),
 * the same arithmetic in the same order. Included after the obstacle distances
 * (edges_segment_clearance, edges_signed_distance) it uses. */

#ifndef RLORCA_ROUTES_H
#define RLORCA_ROUTES_H

#define ROUTE_SLACK 1e-9 /* [m] rounding allowed in a clearance test (rlorca.routes._SLACK) */

/* The columns of a follower's state (rlorca.routes.RouteFollower._state), one row per agent. */
enum {
    RS_INDEX,   /* the waypoint aimed at (a whole number) */
    RS_TESTED,  /* x, y: where the sight test last saw it from */
    RS_MARGIN = RS_TESTED + 2, /* [m] how far the agent may move from there and still see it */
    RS_ROUTABLE, /* 1: the last plan found a route (the sight test applies), 0: steering at the goal */
    RS_GOAL,    /* x, y: the goal the route leads to (NaN: none planned yet) */
    RS_START = RS_GOAL + 2, /* the route's first row in the packed routes */
    RS_COUNT,   /* its waypoints */
    RS_RADIUS,  /* [m] the agent's */
    RS_COLUMNS
};

/* Python's max(a, b) and min(a, b) of two floats: the first unless the second is larger
 * (smaller). */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/* One agent's step at (px, py) on its route r (count rows of x, y, the route's length left
 * from there); s its state row, updated in place. Returns 0 with the target in out[0..1], 1
 * when it lost sight of its waypoint (no target written). */
static int route_step_one(const double *e, const int64_t *owner, Py_ssize_t n_edges, const double *r, double *s,
                          double px, double py, double clearance, double *out) {
    Py_ssize_t last = (Py_ssize_t)s[RS_COUNT] - 1;
    double radius = s[RS_RADIUS];
#define ROUTE_X(k) r[3 * (k)]
#define ROUTE_Y(k) r[3 * (k) + 1]

    /* advance: past each waypoint reached or passed with the next one in sight. */
    Py_ssize_t k = (Py_ssize_t)s[RS_INDEX], before = k;
    int have_distance = 0;
    double distance = 0.0;
    while (k < last) {
        double hx = ROUTE_X(k), hy = ROUTE_Y(k), ax = ROUTE_X(k + 1), ay = ROUTE_Y(k + 1);
        double tx = px - hx, ty = py - hy;
        int reached = sqrt(tx * tx + ty * ty) <= radius;
        int passed = tx * (ax - hx) + ty * (ay - hy) > 0.0;
        if (!(reached || passed)) break;
        if (!have_distance) {
            distance = edges_signed_distance(e, owner, n_edges, px, py);
            have_distance = 1;
        }
        double need = passed ? py_max(radius, py_min(radius + clearance, distance)) : py_min(radius, distance);
        if (!(edges_segment_clearance(e, n_edges, px, py, ax, ay) >= need - ROUTE_SLACK)) break;
        k += 1;
    }
    s[RS_INDEX] = (double)k;
    if (k != before) s[RS_MARGIN] = -1.0;

    /* The sight test of the waypoint aimed at, skipped while it cannot have been lost. */
    if (s[RS_ROUTABLE] != 0.0) {
        double tx = px - s[RS_TESTED], ty = py - s[RS_TESTED + 1];
        if (!(sqrt(tx * tx + ty * ty) < s[RS_MARGIN])) {
            double seen = edges_segment_clearance(e, n_edges, px, py, ROUTE_X(k), ROUTE_Y(k));
            double need = radius;
            if (seen < radius) need = py_min(radius, edges_signed_distance(e, owner, n_edges, px, py));
            s[RS_TESTED] = px;
            s[RS_TESTED + 1] = py;
            s[RS_MARGIN] = seen - radius;
            if (!(seen >= need - ROUTE_SLACK)) return 1;
        }
    }

    /* The aim: the waypoint's direction at the route's length left (the goal on the last leg). */
    double wx = ROUTE_X(k), wy = ROUTE_Y(k);
    out[0] = wx;
    out[1] = wy;
    if (k != last) {
        double dx = wx - px, dy = wy - py;
        double gap = sqrt(dx * dx + dy * dy);
        if (gap != 0.0) {
            double scale = (gap + r[3 * k + 2]) / gap;
            out[0] = px + dx * scale;
            out[1] = py + dy * scale;
        }
    }
#undef ROUTE_X
#undef ROUTE_Y
    return 0;
}

/* route_targets(edges, owner, routes, state, positions, goals, out, flags, clearance, lo, hi)
 * -> how many agents were flagged.
 *
 * Agents lo .. hi - 1 at positions (N, 2), bound for goals (N, 2): state (N, RS_COLUMNS) is
 * the follower's, updated in place, routes (R, 3) every agent's route packed (rows RS_START on,
 * RS_COUNT of them). An agent whose goal is not its state's gets flags[i] = 1 and is left as
 * it is (the caller plans its route, then steps it); one that lost sight of its waypoint,
 * flags[i] = 2 (the caller plans again and aims); every other one flags[i] = 0 and its target
 * in out (N, 2). */
static PyObject *route_targets(PyObject *self, PyObject *args) {
    Py_buffer b_e, b_o, b_r, b_s, b_p, b_g, b_out, b_f;
    double clearance;
    Py_ssize_t lo, hi;
    if (!PyArg_ParseTuple(args, "y*y*y*w*y*y*w*w*dnn:route_targets", &b_e, &b_o, &b_r, &b_s, &b_p, &b_g, &b_out, &b_f,
                          &clearance, &lo, &hi))
        return NULL;
    const double *e = b_e.buf, *routes = b_r.buf, *pos = b_p.buf, *goals = b_g.buf;
    const int64_t *owner = b_o.buf;
    double *state = b_s.buf, *out = b_out.buf;
    uint8_t *flags = b_f.buf;
    Py_ssize_t n_edges = b_e.len / (Py_ssize_t)(4 * sizeof(double)), flagged = 0;
    for (Py_ssize_t i = lo; i < hi; i++) {
        double *s = state + RS_COLUMNS * i;
        if (goals[2 * i] != s[RS_GOAL] || goals[2 * i + 1] != s[RS_GOAL + 1]) { /* new (or first) goal */
            flags[i] = 1;
            flagged++;
            continue;
        }
        int lost = route_step_one(e, owner, n_edges, routes + 3 * (Py_ssize_t)s[RS_START], s, pos[2 * i],
                                  pos[2 * i + 1], clearance, out + 2 * i);
        flags[i] = lost ? 2 : 0;
        flagged += flags[i] != 0;
    }
    PyBuffer_Release(&b_e);
    PyBuffer_Release(&b_o);
    PyBuffer_Release(&b_r);
    PyBuffer_Release(&b_s);
    PyBuffer_Release(&b_p);
    PyBuffer_Release(&b_g);
    PyBuffer_Release(&b_out);
    PyBuffer_Release(&b_f);
    return PyLong_FromSsize_t(flagged);
}

#endif
