/* two_instances.c -- two instances of an exported controller in one process do not interfere.
 *
 * Built by tests/test_codegen.py against `pneucas export controller --name ctl --parameters inputs`
 * (its example plant `ctl_example` closes the loop).  Instance A runs the exported gains, instance
 * B other gains and another initial state; they are stepped interleaved, sample by sample, and
 * then each alone from scratch.  Every voltage and state must be bit-identical between the two
 * schedules, and A and B must differ (or the check would be vacuous).  Exit 0 on success. */
#include <stdio.h>
#include <string.h>
#include "ctl.h"
#include "ctl_example.h"

#define N 2000

typedef struct {
  casadi_real x[6], xi[CTL_N_XI + 1], g[CTL_N_G], p[CTL_N_P];
  ctl_work work;
  ctl_example_work ework;
} instance;

static void init(instance *s, int variant) {
  const casadi_real x0[6] = CTL_X0_INIT, xi0[CTL_N_XI + 1] = CTL_XI0_INIT, g[CTL_N_G] = CTL_G_INIT,
                    p[CTL_N_P] = CTL_P_INIT;
  int i;
  memcpy(s->x, x0, sizeof x0);
  memcpy(s->xi, xi0, sizeof xi0);
  memcpy(s->g, g, sizeof g);
  memcpy(s->p, p, sizeof p);
  if (variant) {
    for (i = 0; i < CTL_N_G; ++i) s->g[i] *= 1.5;
    s->x[1] += 2000.0;
  }
}

/* One sample: measure, control, step the plant.  Returns 0 on success. */
static int sample(instance *s, long k, casadi_real *u) {
  casadi_real t = (casadi_real)k * CTL_DT, ref[4], yp[CTL_EXAMPLE_N_Y], y[CTL_N_Y + 1], xi_next[CTL_N_XI + 1],
              x_next[6], zero = 0.0;
  const int meas[5] = {4, 3, -1, 1, 2}; /* x_p, v_p, a_p (from the plant outputs), P1, P2 in x */
  int i, j = 0;
  if (ctl_example_reference(&t, ref, &s->ework) || ctl_example_plant_outputs(s->x, &zero, yp, &s->ework)) return 1;
#ifdef CTL_Y_x_p
  y[j++] = s->x[meas[0]];
#endif
#ifdef CTL_Y_v_p
  y[j++] = s->x[meas[1]];
#endif
#ifdef CTL_Y_a_p
  y[j++] = yp[CTL_EXAMPLE_Y_a_p];
#endif
#ifdef CTL_Y_P1
  y[j++] = s->x[meas[3]];
#endif
#ifdef CTL_Y_P2
  y[j++] = s->x[meas[4]];
#endif
  if (j != CTL_N_Y) return 2;
  if (ctl_step(y, ref, s->xi, s->g, s->p, u, xi_next, NULL, &s->work)) return 3;
  if (ctl_example_plant_step(s->x, u, x_next, &s->ework)) return 4;
  memcpy(s->x, x_next, sizeof x_next);
  for (i = 0; i < CTL_N_XI; ++i) s->xi[i] = xi_next[i];
  return 0;
}

int main(void) {
  static casadi_real ua[N], ub[N], ua1[N], ub1[N];
  instance a, b;
  long k;
  int differ = 0;
  init(&a, 0);
  init(&b, 1);
  for (k = 0; k < N; ++k)
    if (sample(&a, k, ua + k) || sample(&b, k, ub + k)) return 10;
  init(&a, 0);
  for (k = 0; k < N; ++k)
    if (sample(&a, k, ua1 + k)) return 11;
  init(&b, 1);
  for (k = 0; k < N; ++k)
    if (sample(&b, k, ub1 + k)) return 12;
  if (memcmp(ua, ua1, sizeof ua) || memcmp(ub, ub1, sizeof ub)) {
    printf("instances interfere\n");
    return 1;
  }
  for (k = 0; k < N; ++k) differ |= ua[k] != ub[k];
  if (!differ) {
    printf("instances A and B are identical: the check is vacuous\n");
    return 2;
  }
  printf("ok: %d samples, interleaved == separate, A != B\n", N);
  return 0;
}
