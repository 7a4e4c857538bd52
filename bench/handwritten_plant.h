/* handwritten_plant.h -- the canonical plant (SPEC §1) written by hand in C99, as the practical
 * speed limit for pneucas's generated plant step (bench/bench_codegen.py).  Not generated. */
#ifndef HANDWRITTEN_PLANT_H
#define HANDWRITTEN_PLANT_H

/* Parameter-only constants, computed once by hw_plant_init. */
typedef struct {
  double P_s, P_atm, M, L_2, A, V01, V02, RT, alpha, w, x_v_max, k_v, u_db, tau, u_max;
  double sigma0, sigma1, sigma2, inv_v_s, F_C, dF, k_stop, c_stop;
  double P_cr, inv_r, two_r, r1_r, choked, subsonic; /* nozzle: P_cr, exponents, coefficients */
  int lugre;
} hw_plant;

/* p: the 32 values of pneucas.Params.vector(), in Params.names() order; lugre: 1 = LuGre, 0 = none. */
void hw_plant_init(hw_plant *c, const double *p, int lugre);

/* One classical RK4 step of length h with u (V) held: x (6) -> x_next (6), x = [x_v, P1, P2, v_p, x_p, z]. */
void hw_plant_step(const hw_plant *c, const double *x, double u, double h, double *x_next);

/* Friction force (N) at state x. */
double hw_plant_friction(const hw_plant *c, const double *x);

#endif
