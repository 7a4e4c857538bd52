/* handwritten_plant.h -- the canonical plant (SPEC §1) written by hand in C99, as the practical
 * speed limit for pneucas's generated plant step (bench/bench_codegen.py).  Not generated. */
#ifndef HANDWRITTEN_PLANT_H
#define HANDWRITTEN_PLANT_H

/* Parameter-only constants, computed once by hw_plant_init. */
typedef struct {
  double P_s, P_atm, L_2, A, V01, V02, w, x_v_max, k_v, u_db, u_max, inv_tau, inv_M;
  double aRT, aA;                            /* alpha R T, alpha A: (2.21) */
  double sigma0, sigma1, sigma2, inv_v_s, F_C, dF, k_stop, c_stop;
  double P_cr, inv_r, choked, subsonic;      /* nozzle: critical ratio, 1/r, both coefficients */
  double two_r, r1_r;                        /* 2/r, (r-1)/r: the exponents of -DHW_SPEC_POWERS */
} hw_plant;

/* p: the 32 values of pneucas.Params.vector(), in Params.names() order (LuGre friction). */
void hw_plant_init(hw_plant *c, const double *p);

/* One classical RK4 step of length h with u (V) held: x (6) -> x_next (6), x = [x_v, P1, P2, v_p, x_p, z]. */
void hw_plant_step(const hw_plant *c, const double *x, double u, double h, double *x_next);

#endif
