/* handwritten_plant.c -- the canonical plant (SPEC §1) by hand, in C99: what a careful engineer
 * would write without CasADi, kept as the practical limit for the generated step.
 *
 * Same equations as pneucas.plant, written for speed:
 *  - parameter-only constants (P_cr, the nozzle coefficients, R T, ...) computed once;
 *  - the valve input (limit, deadband) evaluated once per step, since u is held;
 *  - only the active flow branch evaluated: the switching rule (2.3) picks upstream and
 *    downstream pressures, then the nozzle is either choked (no power at all) or subsonic,
 *    with each power of the SPEC formula, q^(2/r) and q^((r+1)/r), computed once;
 *    -DHW_ONE_POW uses one power instead (a = q^(1/r): q^(2/r) = a a, q^((r+1)/r) = q a),
 *    which rounds differently from the SPEC formula;
 *  - min/max as plain comparisons (no libm calls);
 *  - the spool counts as at rest below |x_v| < 1e-200 m, as in pneucas.plant.valve, so the
 *    decaying spool never becomes a subnormal number (compile with -DHW_NO_SPOOL_REST to
 *    see what subnormals cost).
 */
#include <math.h>
#include "handwritten_plant.h"

#define SPOOL_AT_REST 1e-200

void hw_plant_init(hw_plant *c, const double *p, int lugre) {
  double r = p[9], R = p[7], T = p[8], C_d = p[11];
  c->P_s = p[0]; c->P_atm = p[1]; c->M = p[2]; c->L_2 = p[3] / 2; c->A = p[4]; c->V01 = p[5]; c->V02 = p[6];
  c->RT = R * T; c->alpha = p[10]; c->w = p[12]; c->x_v_max = p[13]; c->k_v = p[14]; c->u_db = p[15];
  c->tau = p[16]; c->u_max = p[17]; c->sigma0 = p[18]; c->sigma1 = p[19]; c->sigma2 = p[20];
  c->inv_v_s = 1.0 / p[21]; c->F_C = p[23]; c->dF = p[22] - p[23]; c->k_stop = p[24]; c->c_stop = p[25];
  c->P_cr = pow(2.0 / (r + 1.0), r / (r - 1.0));
  c->inv_r = 1.0 / r;
  c->two_r = 2.0 / r;
  c->r1_r = (r + 1.0) / r;
  c->choked = C_d / sqrt(T) * sqrt(r / R * pow(2.0 / (r + 1.0), (r + 1.0) / (r - 1.0)));
  c->subsonic = C_d / sqrt(T) * sqrt(2.0 * r / (R * (r - 1.0)));
  c->lugre = lugre;
}

/* Normalized flux from P_u to P_d, P_u >= P_d. */
static double flux(const hw_plant *c, double P_u, double P_d) {
  double q;
  if (P_u <= 0.0) return 0.0;
  q = P_d / P_u;
  if (q <= c->P_cr) return c->choked * P_u;
#ifdef HW_ONE_POW
  {
    double a = pow(q, c->inv_r);
    return c->subsonic * P_u * sqrt(a * (a - q));
  }
#else
  return c->subsonic * P_u * sqrt(pow(q, c->two_r) - pow(q, c->r1_r));
#endif
}

/* Mass flow into a chamber at pressure P through the area A_v as this chamber sees it (2.3)-(2.7). */
static double mass_flow(const hw_plant *c, double A_v, double P) {
  double from = A_v >= 0.0 ? c->P_s : P, to = A_v >= 0.0 ? P : c->P_atm;
  return from >= to ? A_v * flux(c, from, to) : -A_v * flux(c, to, from);
}

static void rhs(const hw_plant *c, const double *x, double kvue, double *dx) {
  double x_v = x[0], P1 = x[1], P2 = x[2], v = x[3], x_p = x[4], z = x[5];
  double A_v = c->w * (x_v > c->x_v_max ? c->x_v_max : x_v < -c->x_v_max ? -c->x_v_max : x_v);
  double V1 = c->V01 + c->A * (c->L_2 + x_p), V2 = c->V02 + c->A * (c->L_2 - x_p);
  double Av = c->A * v, F_f = 0.0, dz = 0.0, F_stop = 0.0;
#ifdef HW_NO_SPOOL_REST
  dx[0] = (kvue - x_v) / c->tau;
#else
  dx[0] = (kvue - (fabs(x_v) < SPOOL_AT_REST ? 0.0 : x_v)) / c->tau;
#endif
  dx[1] = c->alpha * (c->RT * mass_flow(c, A_v, P1) - P1 * Av) / V1;
  dx[2] = c->alpha * (c->RT * mass_flow(c, -A_v, P2) + P2 * Av) / V2;
  if (c->lugre) {
    double s = v * c->inv_v_s, g = (c->F_C + c->dF * exp(-s * s)) / c->sigma0;
    dz = v - fabs(v) * z / g;
    F_f = c->sigma0 * z + c->sigma1 * dz + c->sigma2 * v;
  }
  if (x_p > c->L_2) {
    double f = c->k_stop * (x_p - c->L_2) + c->c_stop * v;
    F_stop = f > 0.0 ? -f : 0.0;
  } else if (x_p < -c->L_2) {
    double f = c->k_stop * (-c->L_2 - x_p) - c->c_stop * v;
    F_stop = f > 0.0 ? f : 0.0;
  }
  dx[3] = ((P1 - P2) * c->A - F_f + F_stop) / c->M;
  dx[4] = v;
  dx[5] = dz;
}

void hw_plant_step(const hw_plant *c, const double *x, double u, double h, double *x_next) {
  double k1[6], k2[6], k3[6], k4[6], xs[6], kvue;
  double ul = u > c->u_max ? c->u_max : u < -c->u_max ? -c->u_max : u;
  int i;
  kvue = fabs(ul) <= c->u_db ? 0.0 : c->k_v * copysign(fabs(ul) - c->u_db, ul);
  rhs(c, x, kvue, k1);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h / 2 * k1[i];
  rhs(c, xs, kvue, k2);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h / 2 * k2[i];
  rhs(c, xs, kvue, k3);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h * k3[i];
  rhs(c, xs, kvue, k4);
  for (i = 0; i < 6; ++i) x_next[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

double hw_plant_friction(const hw_plant *c, const double *x) {
  double v = x[3], s = v * c->inv_v_s, g, dz;
  if (!c->lugre) return 0.0;
  g = (c->F_C + c->dF * exp(-s * s)) / c->sigma0;
  dz = v - fabs(v) * x[5] / g;
  return c->sigma0 * x[5] + c->sigma1 * dz + c->sigma2 * v;
}
