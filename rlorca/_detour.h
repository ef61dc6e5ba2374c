/* Detours round parked agents, for rlorca/_kernel.c: the compiled twin of rlorca.detour's
 * search (detour_goal_reference after its early returns: the walls an agent sees, those left
 * out because they hold it or its goal, the straight way's test, then shortest_path's A* in
 * the visibility graph of the walls' polygons). The same arithmetic in the same order as the
 * numpy reference, term for term (each two-term dot product x0 * y0 + x1 * y1, each length
 * sqrt(dx * dx + dy * dy), no fused multiply-add: the build turns contraction off), and the
 * same order of expansion: A* takes the open node of least (estimate, index), which is what
 * the reference's heap of (estimate, index) pairs pops. tests/test_detour.py holds the two
 * equal, bit for bit. The last step (the goal moved along the first leg by the path's
 * length, with Python's math.hypot) stays in Python, shared by both. */

#ifndef RLORCA_DETOUR_H
#define RLORCA_DETOUR_H

#include <math.h>

typedef struct {
    const double *ring; /* (sides, 2) the unit directions of a polygon's corners (rlorca.detour._ring) */
    int sides;
    double cos_side;    /* math.cos(math.pi / sides): a corner lies radius / cos_side out */
    double grow;        /* 1 + 1e-6: and that much farther, so a path along an edge clears the disc */
    double slack;       /* [m] rlorca.detour._SLACK, the rounding allowed in a clearance test */
} DetourShape;

typedef struct {
    double *nodes;   /* (2 + sides * M, 2): start, goal, then the free corners */
    double *ahead;   /* straight distance to the goal: A*'s estimate */
    double *dist;    /* best path length found so far */
    double *f;       /* dist + ahead of the open nodes */
    int *previous;
    uint8_t *state;  /* 0 unseen, 1 open, 2 done */
} DetourScratch;

/* Distance from the segment a -> b to the centre c, minus r (rlorca.detour._segment_clearances). */
static inline double detour_clearance(double ax, double ay, double bx, double by, double cx, double cy, double r) {
    double abx = bx - ax, aby = by - ay;
    double length_sq = abx * abx + aby * aby;
    double t = ((cx - ax) * abx + (cy - ay) * aby) / (length_sq > 0.0 ? length_sq : 1.0);
    t = t > 0.0 ? t : 0.0; /* np.clip(t, 0, 1) */
    t = t < 1.0 ? t : 1.0;
    double dx = (ax + t * abx) - cx, dy = (ay + t * aby) - cy;
    return sqrt(dx * dx + dy * dy) - r;
}

/* Whether the segment a -> b clears every one of the m discs (to within the slack). */
static inline int detour_clear(const DetourShape *sh, double ax, double ay, double bx, double by, const double *c,
                               const double *r, int m) {
    for (int e = 0; e < m; ++e)
        if (!(detour_clearance(ax, ay, bx, by, c[2 * e], c[2 * e + 1], r[e]) >= -sh->slack)) return 0;
    return 1;
}

/* rlorca.detour.shortest_path: from (sx, sy) to (gx, gy) round the m discs c[m * 2], r[m];
 * 1 with the point its first leg leads to and its length, or 0 when there is no path. */
static int detour_shortest(const DetourShape *sh, double sx, double sy, double gx, double gy, const double *c,
                           const double *r, int m, const DetourScratch *w, double first[2], double *length) {
    double *nodes = w->nodes;
    int v = 2;
    nodes[0] = sx, nodes[1] = sy, nodes[2] = gx, nodes[3] = gy;
    for (int d = 0; d < m; ++d) {
        double grown = r[d] / sh->cos_side * sh->grow;
        for (int s = 0; s < sh->sides; ++s) {
            double px = c[2 * d] + grown * sh->ring[2 * s], py = c[2 * d + 1] + grown * sh->ring[2 * s + 1];
            int free = 1;
            for (int e = 0; e < m && free; ++e) {
                double dx = px - c[2 * e], dy = py - c[2 * e + 1];
                free = sqrt(dx * dx + dy * dy) >= r[e] - sh->slack;
            }
            if (free) nodes[2 * v] = px, nodes[2 * v + 1] = py, ++v;
        }
    }
    for (int i = 0; i < v; ++i) {
        double dx = nodes[2 * i] - gx, dy = nodes[2 * i + 1] - gy;
        w->ahead[i] = sqrt(dx * dx + dy * dy);
        w->dist[i] = INFINITY;
        w->previous[i] = -1;
        w->state[i] = 0;
    }
    w->dist[0] = 0.0;
    w->f[0] = w->ahead[0];
    w->state[0] = 1;
    for (;;) {
        int u = -1;
        for (int i = 0; i < v; ++i) /* the open node of least (f, index): the heap's next */
            if (w->state[i] == 1 && (u < 0 || w->f[i] < w->f[u])) u = i;
        if (u < 0) break;
        w->state[u] = 2;
        if (u == 1) break;
        double ux = nodes[2 * u], uy = nodes[2 * u + 1];
        for (int i = 0; i < v; ++i) {
            if (w->state[i] == 2) continue;
            double dx = nodes[2 * i] - ux, dy = nodes[2 * i + 1] - uy;
            double through = w->dist[u] + sqrt(dx * dx + dy * dy);
            if (!(through < w->dist[i]) || !detour_clear(sh, ux, uy, nodes[2 * i], nodes[2 * i + 1], c, r, m)) continue;
            w->dist[i] = through;
            w->previous[i] = u;
            w->f[i] = through + w->ahead[i];
            w->state[i] = 1;
        }
    }
    if (!isfinite(w->dist[1])) return 0;
    int node = 1;
    while (w->previous[node] != 0) node = w->previous[node];
    first[0] = nodes[2 * node], first[1] = nodes[2 * node + 1];
    *length = w->dist[1];
    return 1;
}

/* One agent at (px, py) with its goal (gx, gy) and radius, among the walls it sees (centres
 * c[m * 2], radii r[m], in id order): the discs it keeps out of, those holding it or its goal
 * left out (into kc, kr); 1 with the path's first point and length when the straight way is
 * cut and a path round exists, else 0 (the goal stays). */
static int detour_agent(const DetourShape *sh, double px, double py, double gx, double gy, double radius,
                        const double *c, const double *r, int m, double margin, double *kc, double *kr,
                        const DetourScratch *w, double first[2], double *length) {
    int kept = 0;
    for (int j = 0; j < m; ++j) {
        double keep_out = radius + r[j] + 2.0 * margin;
        double ax = c[2 * j] - px, ay = c[2 * j + 1] - py, bx = c[2 * j] - gx, by = c[2 * j + 1] - gy;
        if (sqrt(ax * ax + ay * ay) > keep_out && sqrt(bx * bx + by * by) > keep_out) {
            kc[2 * kept] = c[2 * j], kc[2 * kept + 1] = c[2 * j + 1], kr[kept] = keep_out;
            ++kept;
        }
    }
    if (kept == 0 || detour_clear(sh, px, py, gx, gy, kc, kr, kept)) return 0;
    return detour_shortest(sh, px, py, gx, gy, kc, kr, kept, w, first, length);
}

/* detour_paths(rows, positions, goals, radii, table, walls, safety_margin, ring, cos_side, grow,
 * slack, first, length, found): for each of the R agents rows[R] (int64, into the N agents at
 * positions[N * 2] with radii[N]) aiming at goals[R * 2], round the walls (walls[N], bool) among
 * its neighbours table[R * K] (int64, -1 in empty slots, any order: taken in index order), as
 * rlorca.detour.detour_goal_reference: found[R] (bool) says where a path round them leads
 * elsewhere than straight, first[R * 2] the point its first leg leads to, length[R] its length. */
static PyObject *detour_paths(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"rows", "positions", "goals", "radii", "table", "walls", "safety_margin", "ring",
                             "cos_side", "grow", "slack", "first", "length", "found", NULL};
    Py_buffer b_rows, b_pos, b_goals, b_radii, b_table, b_walls, b_ring, b_first, b_length, b_found;
    double margin, cos_side, grow, slack;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "y*y*y*y*y*y*dy*dddw*w*w*:detour_paths", kwlist, &b_rows, &b_pos,
                                     &b_goals, &b_radii, &b_table, &b_walls, &margin, &b_ring, &cos_side, &grow, &slack,
                                     &b_first, &b_length, &b_found))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = b_radii.len / (Py_ssize_t)sizeof(double), r_count = b_rows.len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t k = r_count > 0 ? b_table.len / (Py_ssize_t)sizeof(int64_t) / r_count : 0;
    int sides = (int)(b_ring.len / (Py_ssize_t)(2 * sizeof(double)));
    DetourShape sh = {b_ring.buf, sides, cos_side, grow, slack};
    double *heap_d = NULL;
    int *heap_i = NULL;
    uint8_t *heap_u = NULL;
    if (b_pos.len != n * (Py_ssize_t)(2 * sizeof(double)) || b_table.len != r_count * k * (Py_ssize_t)sizeof(int64_t) ||
        b_walls.len != n || b_goals.len != r_count * (Py_ssize_t)(2 * sizeof(double)) ||
        b_first.len != r_count * (Py_ssize_t)(2 * sizeof(double)) ||
        b_length.len != r_count * (Py_ssize_t)sizeof(double) || b_found.len != r_count || sides < 1 ||
        b_ring.len != sides * (Py_ssize_t)(2 * sizeof(double)) || k > MAX_K) {
        PyErr_SetString(PyExc_ValueError, "detour_paths: buffers of inconsistent sizes (rows R, goals R x 2, positions "
                                          "N x 2, radii N, table R x K with K <= 256, walls N, ring S x 2, first R x 2, "
                                          "length R, found R)");
        goto done;
    }
    const int64_t *rows = b_rows.buf, *table = b_table.buf;
    const double *pos = b_pos.buf, *goals = b_goals.buf, *radii = b_radii.buf;
    const uint8_t *walls = b_walls.buf;
    double *first = b_first.buf, *length = b_length.buf;
    uint8_t *found = b_found.buf;
    for (Py_ssize_t a = 0; a < r_count; ++a)
        if (rows[a] < 0 || rows[a] >= n) {
            PyErr_SetString(PyExc_ValueError, "detour_paths: a row out of range");
            goto done;
        }
    for (Py_ssize_t e = 0; e < r_count * k; ++e)
        if (table[e] >= n) {
            PyErr_SetString(PyExc_ValueError, "detour_paths: a neighbour index out of range");
            goto done;
        }
    Py_ssize_t nodes = 2 + (Py_ssize_t)sides * (k > 0 ? k : 1);
    heap_d = PyMem_Malloc(sizeof(double) * (size_t)(2 * nodes + 3 * nodes + 6 * (k > 0 ? k : 1)));
    heap_i = PyMem_Malloc(sizeof(int) * (size_t)(nodes + (k > 0 ? k : 1)));
    heap_u = PyMem_Malloc((size_t)nodes);
    if (!heap_d || !heap_i || !heap_u) {
        PyErr_NoMemory();
        goto done;
    }
    DetourScratch w = {heap_d, heap_d + 2 * nodes, heap_d + 3 * nodes, heap_d + 4 * nodes, heap_i, heap_u};
    double *c = heap_d + 5 * nodes, *rr = c + 2 * (k > 0 ? k : 1), *kc = rr + (k > 0 ? k : 1), *kr = kc + 2 * (k > 0 ? k : 1);
    int *seen = heap_i + nodes;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t a = 0; a < r_count; ++a) {
        int64_t i = rows[a];
        int m = 0;
        for (Py_ssize_t s = 0; s < k; ++s) { /* its neighbours in index order (insertion) */
            int64_t j = table[a * k + s];
            if (j < 0) continue;
            int at = m++;
            while (at > 0 && seen[at - 1] > j) seen[at] = seen[at - 1], --at;
            seen[at] = (int)j;
        }
        int walls_seen = 0;
        for (int s = 0; s < m; ++s)
            if (walls[seen[s]]) {
                c[2 * walls_seen] = pos[2 * seen[s]], c[2 * walls_seen + 1] = pos[2 * seen[s] + 1];
                rr[walls_seen++] = radii[seen[s]];
            }
        found[a] = (uint8_t)detour_agent(&sh, pos[2 * i], pos[2 * i + 1], goals[2 * a], goals[2 * a + 1], radii[i], c,
                                         rr, walls_seen, margin, kc, kr, &w, first + 2 * a, length + a);
        if (!found[a]) first[2 * a] = goals[2 * a], first[2 * a + 1] = goals[2 * a + 1], length[a] = 0.0;
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyMem_Free(heap_d);
    PyMem_Free(heap_i);
    PyMem_Free(heap_u);
    PyBuffer_Release(&b_rows);
    PyBuffer_Release(&b_pos);
    PyBuffer_Release(&b_goals);
    PyBuffer_Release(&b_radii);
    PyBuffer_Release(&b_table);
    PyBuffer_Release(&b_walls);
    PyBuffer_Release(&b_ring);
    PyBuffer_Release(&b_first);
    PyBuffer_Release(&b_length);
    PyBuffer_Release(&b_found);
    return result;
}

/* detour_crowd(positions, goals, radii, active, walls, k, sensing_range, safety_margin, ring,
 * cos_side, grow, slack, first, length, found): rlorca.detour.detour_goals for all N agents at
 * positions[N * 2] (radii[N]) aiming at goals[N * 2], for those active[N] (bool), round the
 * walls[N] (bool) among their k nearest others strictly within sensing_range (the neighbours
 * neighbour_table and decide() choose), taken in index order: found[N], first[N * 2] and
 * length[N] as detour_paths gives them. Only an agent with a wall in range that comes within
 * 1e-6 m of its straight way (a grid of the walls alone finds them) has its neighbours chosen
 * and its way searched: for the others the reference finds the way clear too. */
static PyObject *detour_crowd(PyObject *self, PyObject *args, PyObject *kwargs) {
    static char *kwlist[] = {"positions", "goals", "radii", "active", "walls", "k", "sensing_range", "safety_margin",
                             "ring", "cos_side", "grow", "slack", "first", "length", "found", NULL};
    Py_buffer b_pos, b_goals, b_radii, b_active, b_walls, b_ring, b_first, b_length, b_found;
    int k;
    double sensing_range, margin, cos_side, grow, slack;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "y*y*y*y*y*iddy*dddw*w*w*:detour_crowd", kwlist, &b_pos, &b_goals,
                                     &b_radii, &b_active, &b_walls, &k, &sensing_range, &margin, &b_ring, &cos_side,
                                     &grow, &slack, &b_first, &b_length, &b_found))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = b_radii.len / (Py_ssize_t)sizeof(double);
    int sides = (int)(b_ring.len / (Py_ssize_t)(2 * sizeof(double)));
    DetourShape sh = {b_ring.buf, sides, cos_side, grow, slack};
    Others all = {0}, wo = {0};
    Candidates cand = {NULL, NULL};
    double *wpos = NULL, *heap_d = NULL;
    int64_t *windex = NULL, *chosen = NULL;
    int *heap_i = NULL;
    uint8_t *heap_u = NULL;
    int grid_ready = 0;
    if (b_pos.len != n * (Py_ssize_t)(2 * sizeof(double)) || b_goals.len != b_pos.len || b_active.len != n ||
        b_walls.len != n || b_first.len != b_pos.len || b_length.len != b_radii.len || b_found.len != n ||
        sides < 1 || b_ring.len != sides * (Py_ssize_t)(2 * sizeof(double)) || k < 1 || k > MAX_K ||
        !(sensing_range > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "detour_crowd: buffers of inconsistent sizes (positions, goals, first N x 2; "
                                          "radii, length N; active, walls, found N; ring S x 2), k out of [1, 256] or "
                                          "sensing_range not positive");
        goto done;
    }
    const double *pos = b_pos.buf, *goals = b_goals.buf, *radii = b_radii.buf;
    const uint8_t *active = b_active.buf, *walls = b_walls.buf;
    double *first = b_first.buf, *length = b_length.buf;
    uint8_t *found = b_found.buf;
    memset(found, 0, (size_t)n);
    Py_ssize_t nw = 0;
    for (Py_ssize_t j = 0; j < n; ++j) nw += walls[j] != 0;
    Py_ssize_t nodes = 2 + (Py_ssize_t)sides * k, room = n > 0 ? n : 1;
    wpos = PyMem_Malloc(sizeof(double) * 2 * (size_t)(nw > 0 ? nw : 1));
    windex = PyMem_Malloc(sizeof(int64_t) * (size_t)(nw > 0 ? nw : 1));
    cand.d = PyMem_Malloc(sizeof(double) * (size_t)room);
    cand.i = PyMem_Malloc(sizeof(int64_t) * (size_t)room);
    chosen = PyMem_Malloc(sizeof(int64_t) * (size_t)k);
    heap_d = PyMem_Malloc(sizeof(double) * (size_t)(5 * nodes + 6 * k));
    heap_i = PyMem_Malloc(sizeof(int) * (size_t)(nodes + k));
    heap_u = PyMem_Malloc((size_t)nodes);
    if (!wpos || !windex || !cand.d || !cand.i || !chosen || !heap_d || !heap_i || !heap_u) {
        PyErr_NoMemory();
        goto done;
    }
    nw = 0;
    for (Py_ssize_t j = 0; j < n; ++j)
        if (walls[j]) wpos[2 * nw] = pos[2 * j], wpos[2 * nw + 1] = pos[2 * j + 1], windex[nw++] = j;
    wo.pos = wpos;
    wo.m = nw;
    all.pos = pos;
    all.m = n;
    if (grid_build(&wo, sensing_range, GRID_REACH) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    DetourScratch w = {heap_d, heap_d + 2 * nodes, heap_d + 3 * nodes, heap_d + 4 * nodes, heap_i, heap_u};
    double *c = heap_d + 5 * nodes, *rr = c + 2 * k, *kc = rr + k, *kr = kc + 2 * k;
    int *seen = heap_i + nodes;
    double limit = sensing_range * sensing_range;
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (!active[i] || nw == 0) continue;
        double x = pos[2 * i], y = pos[2 * i + 1], gx = goals[2 * i], gy = goals[2 * i + 1];
        int near_way = 0;
        /* a wall in range near the straight way (the agent's K nearest are a subset of those in range) */
#define NEAR_WAY(jx, jy, j)                                                                                     \
        do {                                                                                                    \
            double dx = (jx) - x, dy = (jy) - y;                                                                \
            if ((j) != i && dx * dx + dy * dy < limit &&                                                        \
                detour_clearance(x, y, gx, gy, (jx), (jy), radii[i] + radii[j] + 2.0 * margin) < 1e-6)         \
                near_way = 1;                                                                                   \
        } while (0)
        if (wo.cells == NULL || !isfinite(x) || !isfinite(y)) {
            for (Py_ssize_t e = 0; e < nw && !near_way; ++e) NEAR_WAY(wpos[2 * e], wpos[2 * e + 1], windex[e]);
        } else {
            Py_ssize_t from[2 * MAX_REACH + 1], to[2 * MAX_REACH + 1];
            int columns = grid_block(&wo, x, y, from, to);
            for (int col = 0; col < columns && !near_way; ++col)
                for (Py_ssize_t e = from[col]; e < to[col] && !near_way; ++e)
                    NEAR_WAY(wo.cell_pos[2 * e], wo.cell_pos[2 * e + 1], windex[wo.cells[e].index]);
        }
#undef NEAR_WAY
        if (!near_way) continue;
        if (!grid_ready) {
            if (grid_build(&all, sensing_range, GRID_REACH) < 0) {
                PyErr_NoMemory();
                goto done;
            }
            grid_ready = 1;
        }
        int m = select_neighbours(sensing_range, &all, x, y, i, k, &cand, chosen), walls_seen = 0;
        for (int s = 0; s < m; ++s) { /* in index order (insertion) */
            int at = s;
            while (at > 0 && seen[at - 1] > chosen[s]) seen[at] = seen[at - 1], --at;
            seen[at] = (int)chosen[s];
        }
        for (int s = 0; s < m; ++s)
            if (walls[seen[s]]) {
                c[2 * walls_seen] = pos[2 * seen[s]], c[2 * walls_seen + 1] = pos[2 * seen[s] + 1];
                rr[walls_seen++] = radii[seen[s]];
            }
        found[i] = (uint8_t)detour_agent(&sh, x, y, gx, gy, radii[i], c, rr, walls_seen, margin, kc, kr, &w,
                                         first + 2 * i, length + i);
    }
    result = Py_None;
    Py_INCREF(result);
done:
    grid_free(&wo);
    grid_free(&all);
    PyMem_Free(wpos);
    PyMem_Free(windex);
    PyMem_Free(cand.d);
    PyMem_Free(cand.i);
    PyMem_Free(chosen);
    PyMem_Free(heap_d);
    PyMem_Free(heap_i);
    PyMem_Free(heap_u);
    PyBuffer_Release(&b_pos);
    PyBuffer_Release(&b_goals);
    PyBuffer_Release(&b_radii);
    PyBuffer_Release(&b_active);
    PyBuffer_Release(&b_walls);
    PyBuffer_Release(&b_ring);
    PyBuffer_Release(&b_first);
    PyBuffer_Release(&b_length);
    PyBuffer_Release(&b_found);
    return result;
}

#endif
