/* handwritten_plant.c -- the canonical plant (SPEC §1, LuGre friction) by hand, in C99: what a
 * careful engineer would write without CasADi, kept as the practical limit for the generated step.
 *
 * Same equations as pneucas.plant, written for speed:
 *  - parameter-only constants (P_cr, the nozzle coefficients, alpha R T, 1/tau, 1/M ...) computed
 *    once, in hw_plant_init;
 *  - the valve input (limit, deadband) evaluated once per step, since u is held;
 *  - per RK4 stage one nozzle evaluation per chamber, and only the branch that applies: the
 *    switching rule (2.3) picks the two pressures, the flow direction picks upstream and
 *    downstream, then the nozzle is either choked (no power at all) or subsonic with one power,
 *    a = q^(1/r), since q^(2/r) - q^((r+1)/r) = a (a - q) (-DHW_SPEC_POWERS: the SPEC's form
 *    with two powers, as pneucas evaluates it); the end stops are evaluated only beyond +-L/2;
 *  - a spool at rest (|x_v| < 1e-200 m, see below) gives no flow, so the nozzles are skipped:
 *    the mass flow dropped is below 1e-198 kg/s, under the rounding of the other term of (2.21)
 *    unless |v_p| < 1e-179 m/s.  In the benchmark's scenario (6.2) the spool is at rest
 *    for the last ~14 s of 20.  -DHW_EXACT_FLOWS evaluates every nozzle whenever A_v != 0, as
 *    the SPEC formula does;
 *  - min/max as plain comparisons (no libm calls);
 *  - the spool counts as at rest below |x_v| < 1e-200 m, as in pneucas.plant.valve, so the
 *    decaying spool never becomes a subnormal number (compile with -DHW_NO_SPOOL_REST to
 *    see what subnormals cost).
 * Multiplications by hoisted reciprocals round differently from pneucas's divisions; the harness
 * checks that the trajectories agree to 1e-12 of each state's range.
 */
#include <math.h>
#include "handwritten_plant.h"

#define SPOOL_AT_REST 1e-200

void hw_plant_init(hw_plant *c, const double *p) {
  double r = p[9], R = p[7], T = p[8], C_d = p[11];
  c->P_s = p[0]; c->P_atm = p[1]; c->inv_M = 1.0 / p[2]; c->L_2 = p[3] / 2; c->A = p[4]; c->V01 = p[5];
  c->V02 = p[6]; c->aRT = p[10] * R * T; c->aA = p[10] * p[4]; c->w = p[12]; c->x_v_max = p[13]; c->k_v = p[14];
  c->u_db = p[15]; c->inv_tau = 1.0 / p[16]; c->u_max = p[17]; c->sigma0 = p[18]; c->sigma1 = p[19];
  c->sigma2 = p[20]; c->inv_v_s = 1.0 / p[21]; c->F_C = p[23]; c->dF = p[22] - p[23]; c->k_stop = p[24];
  c->c_stop = p[25];
  c->P_cr = pow(2.0 / (r + 1.0), r / (r - 1.0));
  c->inv_r = 1.0 / r;
  c->two_r = 2.0 / r;
  c->r1_r = (r - 1.0) / r;
  c->choked = C_d / sqrt(T) * sqrt(r / R * pow(2.0 / (r + 1.0), (r + 1.0) / (r - 1.0)));
  c->subsonic = C_d / sqrt(T) * sqrt(2.0 * r / (R * (r - 1.0)));
}

/* Normalized flux from P_u to P_d, P_u >= P_d (SPEC §1 nozzle). */
static double flux(const hw_plant *c, double P_u, double P_d) {
  double q, a;
  if (P_u <= 0.0) return 0.0;
  q = P_d / P_u;
  if (q <= c->P_cr) return c->choked * P_u;
#ifdef HW_SPEC_POWERS /* the SPEC's form, q^(2/r) - q^(2/r) q^((r-1)/r): two powers, as pneucas.plant.flow */
  a = pow(q, c->two_r);
  return c->subsonic * P_u * sqrt(a - a * pow(q, c->r1_r));
#else
  a = pow(q, c->inv_r);
  return c->subsonic * P_u * sqrt(a * (a - q));
#endif
}

/* Signed flux from side a to side b: psi(a, b) = -psi(b, a). */
static double psi(const hw_plant *c, double P_a, double P_b) {
  return P_a >= P_b ? flux(c, P_a, P_b) : -flux(c, P_b, P_a);
}

static void rhs(const hw_plant *c, const double *x, double kvue, double *dx) {
  double x_v = x[0], P1 = x[1], P2 = x[2], v = x[3], x_p = x[4], z = x[5];
  double A_v = c->w * (x_v > c->x_v_max ? c->x_v_max : x_v < -c->x_v_max ? -c->x_v_max : x_v);
  double V1 = c->V01 + c->A * (c->L_2 + x_p), V2 = c->V02 + c->A * (c->L_2 - x_p);
  double Av = c->aA * v, m1 = 0.0, m2 = 0.0, s = v * c->inv_v_s, dz, F = (P1 - P2) * c->A;
#ifdef HW_NO_SPOOL_REST
  dx[0] = (kvue - x_v) * c->inv_tau;
#else
  dx[0] = (kvue - (fabs(x_v) < SPOOL_AT_REST ? 0.0 : x_v)) * c->inv_tau;
#endif
#ifndef HW_EXACT_FLOWS
  if (fabs(x_v) < SPOOL_AT_REST) { /* spool at rest: no flow (see the file's head) */
  } else
#endif
  if (A_v > 0.0) { /* (2.3)-(2.7): chamber 1 charges from P_s, chamber 2 exhausts to P_atm */
    m1 = A_v * psi(c, c->P_s, P1);
    m2 = -A_v * psi(c, P2, c->P_atm);
  } else if (A_v < 0.0) {
    m1 = A_v * psi(c, P1, c->P_atm);
    m2 = -A_v * psi(c, c->P_s, P2);
  }
  dx[1] = (c->aRT * m1 - P1 * Av) / V1; /* (2.21) */
  dx[2] = (c->aRT * m2 + P2 * Av) / V2;
  dz = v - fabs(v) * z * c->sigma0 / (c->F_C + c->dF * exp(-s * s)); /* (3.10) */
  F -= c->sigma0 * z + c->sigma1 * dz + c->sigma2 * v;
  if (x_p > c->L_2) { /* end stops, pneucas.plant.piston */
    double f = c->k_stop * (x_p - c->L_2) + c->c_stop * v;
    if (f > 0.0) F -= f;
  } else if (x_p < -c->L_2) {
    double f = c->k_stop * (-c->L_2 - x_p) - c->c_stop * v;
    if (f > 0.0) F += f;
  }
  dx[3] = F * c->inv_M; /* (2.22) */
  dx[4] = v;
  dx[5] = dz;
}

void hw_plant_step(const hw_plant *c, const double *x, double u, double h, double *x_next) {
  double k1[6], k2[6], k3[6], k4[6], xs[6], kvue, h2 = 0.5 * h, h6 = h / 6.0;
  double ul = u > c->u_max ? c->u_max : u < -c->u_max ? -c->u_max : u;
  int i;
  kvue = fabs(ul) <= c->u_db ? 0.0 : c->k_v * (ul > 0.0 ? ul - c->u_db : ul + c->u_db);
  rhs(c, x, kvue, k1);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h2 * k1[i];
  rhs(c, xs, kvue, k2);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h2 * k2[i];
  rhs(c, xs, kvue, k3);
  for (i = 0; i < 6; ++i) xs[i] = x[i] + h * k3[i];
  rhs(c, xs, kvue, k4);
  for (i = 0; i < 6; ++i) x_next[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}
