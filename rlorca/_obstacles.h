/* The ORCA half-planes of static obstacle edges, for rlorca/_kernel.c: the compiled twin of
 * rlorca.obstacles.obstacle_lines (RVO2's Agent::computeNewVelocity, obstacle part), the
 * same arithmetic in the same order. Lines are (point x, point y, direction x, direction y),
 * permitted side to the left of the direction. */

#ifndef RLORCA_OBSTACLES_H
#define RLORCA_OBSTACLES_H

#include <math.h>

#define OBST_RVO_EPSILON 1e-5 /* [m/s] RVO2's tolerance in the "already covered" test */

typedef struct {
    const double *points;     /* (V, 2) [m] vertices */
    const double *directions; /* (V, 2) unit direction of the edge leaving each vertex */
    const int64_t *next;      /* (V,) the next vertex on the same polygon */
    const int64_t *prev;      /* (V,) the previous one */
    const uint8_t *convex;    /* (V,) whether the polygon turns left (or goes straight) there */
    Py_ssize_t count;         /* V */
} ObstacleMap;

typedef struct { double dist_sq; Py_ssize_t vertex; } EdgeNear;

static double obst_cross(double ax, double ay, double bx, double by) { return ax * by - ay * bx; }

/* The edges strictly closer than range whose line the agent is strictly right of, nearest
 * first (ties: lower index first), into near[]; returns how many. */
static int obst_edges_in_range(const ObstacleMap *m, double px, double py, double range, EdgeNear *near) {
    int count = 0;
    for (Py_ssize_t v = 0; v < m->count; v++) {
        const double *a = m->points + 2 * v, *b = m->points + 2 * m->next[v];
        double abx = b[0] - a[0], aby = b[1] - a[1];
        double relx = px - a[0], rely = py - a[1];
        double left_of = abx * rely - aby * relx;
        double r = (relx * abx + rely * aby) / (abx * abx + aby * aby);
        double s = r < 0.0 ? 0.0 : (r > 1.0 ? 1.0 : r);
        double gx = relx - s * abx, gy = rely - s * aby;
        double dist_sq = gx * gx + gy * gy;
        if (!(left_of < 0.0 && dist_sq < range * range)) continue;
        int i = count++;
        while (i > 0 && (near[i - 1].dist_sq > dist_sq)) { near[i] = near[i - 1]; i--; }
        near[i].dist_sq = dist_sq;
        near[i].vertex = v;
    }
    return count;
}

static void obst_leg_left(double rx, double ry, double dist_sq, double radius, double out[2]) {
    double leg = sqrt(dist_sq - radius * radius);
    out[0] = (rx * leg - ry * radius) / dist_sq;
    out[1] = (rx * radius + ry * leg) / dist_sq;
}

static void obst_leg_right(double rx, double ry, double dist_sq, double radius, double out[2]) {
    double leg = sqrt(dist_sq - radius * radius);
    out[0] = (rx * leg + ry * radius) / dist_sq;
    out[1] = (-rx * radius + ry * leg) / dist_sq;
}

static void obst_circle_line(double vx, double vy, double cx, double cy, double cut_radius, double *line) {
    double wx = vx - cx, wy = vy - cy;
    double norm = sqrt(wx * wx + wy * wy);
    if (norm == 0.0) { wx = -cx; wy = -cy; norm = sqrt(cx * cx + cy * cy); }
    double ux = wx / norm, uy = wy / norm;
    line[0] = cx + cut_radius * ux;
    line[1] = cy + cut_radius * uy;
    line[2] = uy;
    line[3] = -ux;
}

static int obst_covered(const double *lines, int k, double inv_tau, double radius, double r1x, double r1y,
                        double r2x, double r2y) {
    for (int j = 0; j < k; j++) {
        const double *l = lines + 4 * j;
        if (obst_cross(inv_tau * r1x - l[0], inv_tau * r1y - l[1], l[2], l[3]) - inv_tau * radius >= -OBST_RVO_EPSILON &&
            obst_cross(inv_tau * r2x - l[0], inv_tau * r2y - l[1], l[2], l[3]) - inv_tau * radius >= -OBST_RVO_EPSILON)
            return 1;
    }
    return 0;
}

static int obst_push(double *lines, int k, double px, double py, double dx, double dy) {
    lines[4 * k] = px;
    lines[4 * k + 1] = py;
    lines[4 * k + 2] = dx;
    lines[4 * k + 3] = dy;
    return k + 1;
}

/* The half-plane of one edge (first vertex v1) given the lines so far; returns the new count. */
static int obst_edge_line(const ObstacleMap *m, double px, double py, double vx, double vy, double radius,
                          double inv_tau, double push_rate, Py_ssize_t v1, double *lines, int k) {
    const double *pts = m->points, *dirs = m->directions;
    Py_ssize_t v2 = m->next[v1];
    double r1x = pts[2 * v1] - px, r1y = pts[2 * v1 + 1] - py;
    double r2x = pts[2 * v2] - px, r2y = pts[2 * v2 + 1] - py;
    if (obst_covered(lines, k, inv_tau, radius, r1x, r1y, r2x, r2y)) return k;
    double radius_sq = radius * radius;
    double dist_sq1 = r1x * r1x + r1y * r1y, dist_sq2 = r2x * r2x + r2y * r2y;
    double ex = pts[2 * v2] - pts[2 * v1], ey = pts[2 * v2 + 1] - pts[2 * v1 + 1];
    double s = (-r1x * ex - r1y * ey) / (ex * ex + ey * ey);
    double gx = -r1x - s * ex, gy = -r1y - s * ey;
    double dist_sq_line = gx * gx + gy * gy;

    /* Already touching: a vertex or the edge itself. Only moving away is permitted. */
    if (s < 0.0 && dist_sq1 <= radius_sq) {
        if (m->convex[v1]) {
            double n = sqrt(dist_sq1), push = push_rate * (radius - n) / n;
            k = obst_push(lines, k, -r1x * push, -r1y * push, -r1y / n, r1x / n);
        }
        return k;
    }
    if (s > 1.0 && dist_sq2 <= radius_sq) {
        if (m->convex[v2] && obst_cross(r2x, r2y, dirs[2 * v2], dirs[2 * v2 + 1]) >= 0.0) {
            double n = sqrt(dist_sq2), push = push_rate * (radius - n) / n;
            k = obst_push(lines, k, -r2x * push, -r2y * push, -r2y / n, r2x / n);
        }
        return k;
    }
    if (s >= 0.0 && s <= 1.0 && dist_sq_line <= radius_sq) {
        double push = push_rate * (radius - sqrt(dist_sq_line));
        return obst_push(lines, k, dirs[2 * v1 + 1] * push, -dirs[2 * v1] * push, -dirs[2 * v1], -dirs[2 * v1 + 1]);
    }

    /* No contact: the legs. Seen obliquely, both come from one vertex; at a non-convex
     * vertex, a leg extends the cut-off line. */
    double left[2], right[2];
    if (s < 0.0 && dist_sq_line <= radius_sq) {
        if (!m->convex[v1]) return k;
        v2 = v1;
        obst_leg_left(r1x, r1y, dist_sq1, radius, left);
        obst_leg_right(r1x, r1y, dist_sq1, radius, right);
    } else if (s > 1.0 && dist_sq_line <= radius_sq) {
        if (!m->convex[v2]) return k;
        v1 = v2;
        obst_leg_left(r2x, r2y, dist_sq2, radius, left);
        obst_leg_right(r2x, r2y, dist_sq2, radius, right);
    } else {
        if (m->convex[v1]) obst_leg_left(r1x, r1y, dist_sq1, radius, left);
        else { left[0] = -dirs[2 * v1]; left[1] = -dirs[2 * v1 + 1]; }
        if (m->convex[v2]) obst_leg_right(r2x, r2y, dist_sq2, radius, right);
        else { right[0] = dirs[2 * v1]; right[1] = dirs[2 * v1 + 1]; }
    }

    /* A leg may not point into the neighbouring edge at a convex vertex. */
    int left_foreign = 0, right_foreign = 0;
    Py_ssize_t before = m->prev[v1];
    if (m->convex[v1] && obst_cross(left[0], left[1], -dirs[2 * before], -dirs[2 * before + 1]) >= 0.0) {
        left[0] = -dirs[2 * before]; left[1] = -dirs[2 * before + 1]; left_foreign = 1;
    }
    if (m->convex[v2] && obst_cross(right[0], right[1], dirs[2 * v2], dirs[2 * v2 + 1]) <= 0.0) {
        right[0] = dirs[2 * v2]; right[1] = dirs[2 * v2 + 1]; right_foreign = 1;
    }

    double lcx = inv_tau * (pts[2 * v1] - px), lcy = inv_tau * (pts[2 * v1 + 1] - py);
    double rcx = inv_tau * (pts[2 * v2] - px), rcy = inv_tau * (pts[2 * v2 + 1] - py);
    double cx = rcx - lcx, cy = rcy - lcy;
    int one_vertex = v1 == v2;
    double t = one_vertex ? 0.5 : ((vx - lcx) * cx + (vy - lcy) * cy) / (cx * cx + cy * cy);
    double t_left = (vx - lcx) * left[0] + (vy - lcy) * left[1];
    double t_right = (vx - rcx) * right[0] + (vy - rcy) * right[1];
    double cut = radius * inv_tau;

    if ((t < 0.0 && t_left < 0.0) || (one_vertex && t_left < 0.0 && t_right < 0.0)) {
        obst_circle_line(vx, vy, lcx, lcy, cut, lines + 4 * k);
        return k + 1;
    }
    if (t > 1.0 && t_right < 0.0) {
        obst_circle_line(vx, vy, rcx, rcy, cut, lines + 4 * k);
        return k + 1;
    }
    double d_cut = (t < 0.0 || t > 1.0 || one_vertex) ? INFINITY
        : (vx - lcx - t * cx) * (vx - lcx - t * cx) + (vy - lcy - t * cy) * (vy - lcy - t * cy);
    double d_left = t_left < 0.0 ? INFINITY
        : (vx - lcx - t_left * left[0]) * (vx - lcx - t_left * left[0]) + (vy - lcy - t_left * left[1]) * (vy - lcy - t_left * left[1]);
    double d_right = t_right < 0.0 ? INFINITY
        : (vx - rcx - t_right * right[0]) * (vx - rcx - t_right * right[0]) + (vy - rcy - t_right * right[1]) * (vy - rcy - t_right * right[1]);
    if (d_cut <= d_left && d_cut <= d_right) {
        double dx = -dirs[2 * v1], dy = -dirs[2 * v1 + 1];
        return obst_push(lines, k, lcx - cut * dy, lcy + cut * dx, dx, dy);
    }
    if (d_left <= d_right) {
        if (left_foreign) return k;
        return obst_push(lines, k, lcx - cut * left[1], lcy + cut * left[0], left[0], left[1]);
    }
    if (right_foreign) return k;
    double dx = -right[0], dy = -right[1];
    return obst_push(lines, k, rcx - cut * dy, rcy + cut * dx, dx, dy);
}

/* All the obstacle half-planes of one agent into lines[] (room for 4 * V doubles), near[]
 * scratch for V edges; returns how many. */
static int obstacle_lines(const ObstacleMap *m, double px, double py, double vx, double vy, double radius,
                          double time_horizon_obst, double range, double push_rate, EdgeNear *near, double *lines) {
    int edges = obst_edges_in_range(m, px, py, range, near);
    double inv_tau = 1.0 / time_horizon_obst;
    int k = 0;
    for (int e = 0; e < edges; e++)
        k = obst_edge_line(m, px, py, vx, vy, radius, inv_tau, push_rate, near[e].vertex, lines, k);
    return k;
}

#endif
