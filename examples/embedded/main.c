/*
 * main.c -- an example firmware loop: the whole closed loop of a navsym scenario in C.
 *
 * Every agent runs the same generated controller navctrl_u() on what it knows:
 *   - its own position;
 *   - one neighbour slot per formation edge at the agent (communication), with the
 *     offset signed by the edge's direction;
 *   - the agents and obstacles closer than d (sensing).
 * The single-integrator dynamics q_i' = u_i are integrated with classical RK4 at a fixed
 * step, exactly as navsym.simulate(model, method="rk4", dt=DT, t_final=T_FINAL) does, and
 * the final positions are printed, one agent per line, with 17 significant digits.
 *
 * On a robot, agent_velocity() is the body of the control task: fill the slots from the
 * radio and the range sensor, call navctrl_u(), send u to the motor controller.
 *
 * Build: see the Makefile (make run, make arm, make qemu).
 */
#include <stdio.h>

#include "navctrl.h"
#include "navctrl_scenario.h"

#ifndef DT
#define DT 0.01
#endif
#ifndef T_FINAL
#define T_FINAL 20.0
#endif

#define N NAVCTRL_N_AGENTS
#define DIM NAVCTRL_DIM

typedef navctrl_real real;

static real dist2(const real *a, const real *b) {
  real s = 0;
  int c;
  for (c = 0; c < DIM; ++c) s += (a[c] - b[c]) * (a[c] - b[c]);
  return s;
}

/* u_i from what agent i knows at configuration q; returns navctrl_u's code. */
static int agent_velocity(int i, real q[N][DIM], real u[DIM]) {
  real nb[NAVCTRL_MAX_NEIGHBOURS > 0 ? NAVCTRL_MAX_NEIGHBOURS : 1][DIM];
  real off[NAVCTRL_MAX_NEIGHBOURS > 0 ? NAVCTRL_MAX_NEIGHBOURS : 1][DIM];
  real sa[NAVCTRL_MAX_SENSED_AGENTS > 0 ? NAVCTRL_MAX_SENSED_AGENTS : 1][DIM];
  real so[NAVCTRL_MAX_SENSED_OBSTACLES > 0 ? NAVCTRL_MAX_SENSED_OBSTACLES : 1][DIM];
  const real d2 = (real)NAVCTRL_SC_D * (real)NAVCTRL_SC_D;
  int e, j, c, n_nb = 0, n_sa = 0, n_so = 0;

  /* Communication: one slot per edge at i; the offset's sign follows the direction. */
  for (e = 0; e < NAVCTRL_N_EDGES; ++e) {
    const int from = navctrl_sc_edges[e][0], to = navctrl_sc_edges[e][1];
    if (from != i && to != i) continue;
    if (n_nb == NAVCTRL_MAX_NEIGHBOURS) return NAVCTRL_EBADCOUNT;
    for (c = 0; c < DIM; ++c) {
      nb[n_nb][c] = q[from == i ? to : from][c];
      off[n_nb][c] = from == i ? navctrl_sc_offsets[e][c] : -navctrl_sc_offsets[e][c];
    }
    ++n_nb;
  }
  /* Sensing: agents and obstacles strictly closer than d, in index order. */
  for (j = 0; j < N; ++j) {
    if (j == i || !(dist2(q[i], q[j]) < d2)) continue;
    if (n_sa == NAVCTRL_MAX_SENSED_AGENTS) return NAVCTRL_EBADCOUNT;
    for (c = 0; c < DIM; ++c) sa[n_sa][c] = q[j][c];
    ++n_sa;
  }
  for (j = 0; j < NAVCTRL_N_OBSTACLES; ++j) {
    if (!(dist2(q[i], navctrl_sc_obstacles[j]) < d2)) continue;
    if (n_so == NAVCTRL_MAX_SENSED_OBSTACLES) return NAVCTRL_EBADCOUNT;
    for (c = 0; c < DIM; ++c) so[n_so][c] = navctrl_sc_obstacles[j][c];
    ++n_so;
  }
  return navctrl_u(q[i], n_nb, &nb[0][0], &off[0][0], n_sa, &sa[0][0], n_so, &so[0][0],
                   u, 0, 0);
}

static int velocities(real q[N][DIM], real v[N][DIM]) {
  int i, rc;
  for (i = 0; i < N; ++i) {
    rc = agent_velocity(i, q, v[i]);
    if (rc != NAVCTRL_OK) return rc;
  }
  return NAVCTRL_OK;
}

/* y = q + h k, for every agent. */
static void axpy(real q[N][DIM], real h, real k[N][DIM], real y[N][DIM]) {
  int i, c;
  for (i = 0; i < N; ++i)
    for (c = 0; c < DIM; ++c) y[i][c] = q[i][c] + h * k[i][c];
}

int main(void) {
  static real q[N][DIM], k1[N][DIM], k2[N][DIM], k3[N][DIM], k4[N][DIM], y[N][DIM];
  const real dt = (real)DT, half = (real)0.5 * dt, sixth = dt / (real)6.0;
  const long steps = (long)((double)T_FINAL / (double)DT + 0.5);
  long s;
  int i, c, rc;

  for (i = 0; i < N; ++i)
    for (c = 0; c < DIM; ++c) q[i][c] = navctrl_sc_positions[i][c];
  for (s = 0; s < steps; ++s) {
    /* Classical RK4, term for term as navsym.simulate's fixed-step method. */
    if ((rc = velocities(q, k1)) != NAVCTRL_OK) break;
    axpy(q, half, k1, y);
    if ((rc = velocities(y, k2)) != NAVCTRL_OK) break;
    axpy(q, half, k2, y);
    if ((rc = velocities(y, k3)) != NAVCTRL_OK) break;
    axpy(q, dt, k3, y);
    if ((rc = velocities(y, k4)) != NAVCTRL_OK) break;
    for (i = 0; i < N; ++i)
      for (c = 0; c < DIM; ++c)
        q[i][c] += sixth * (k1[i][c] + (real)2.0 * k2[i][c] + (real)2.0 * k3[i][c] + k4[i][c]);
  }
  if (s < steps) {
    printf("stopped at step %ld of %ld: controller returned %d\n", s, steps, rc);
    return 1;
  }
  printf("steps %ld dt %.17g\n", steps, (double)dt);
  for (i = 0; i < N; ++i) {
    for (c = 0; c < DIM; ++c) printf(c ? " %.17g" : "%.17g", (double)q[i][c]);
    printf("\n");
  }
  return 0;
}
