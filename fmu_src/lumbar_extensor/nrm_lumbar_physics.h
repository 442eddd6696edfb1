/* nrm_lumbar_physics.h -- the equations of the lumbar-extensor model in C,
 * one function for each of nrm_lumbar_physics.py, with the same names and
 * the same arithmetic (the Python module is the readable reference; the
 * tests hold the two equal). SI units: moments N.m, lengths m, times s,
 * masses kg, angles rad, angular velocities rad/s. A Python function that
 * returns a tuple writes its parts through pointers here. */
#ifndef NRM_LUMBAR_PHYSICS_H
#define NRM_LUMBAR_PHYSICS_H

#include "nrm_limits.h"

#define TWO_PI (2.0 * NRM_PI)

/* mechanics */
double load_moment(double m, double r_load, double g);
double trunk_acceleration(double M_m, double M_load, double M_ext, double Theta);
void reference_motion(double t, double A0, double A1, double Omega, double *phi,
                      double *omega, double *alpha, double *jerk);

/* muscle */
double muscle_length(double phi, double r_L, double l0);
double force_length(double phi, double r_L, double l0, double l_opt, double epsilon);
double force_length_slope(double phi, double r_L, double l0, double l_opt, double epsilon);
double force_velocity(double omega, double r_L, double v_m, double a0, double a1,
                      double a2, double a3);
double force_velocity_slope(double omega, double r_L, double v_m, double a0, double a1,
                            double a2, double a3);
double muscle_moment(double M_max, double a, double fit, double f_fl, double f_fv);
double fitness_rate(double fit, double a, double fit_min, double T_fat, double T_rec);
double inverse_fitness_rate(double fit, double f_fat, double fit_min, double T_fat,
                            double T_rec);
double required_f_fat(double alpha, double M_resist, double Theta, double M_max,
                      double f_fl, double f_fv);

/* measurement */
double sensor_rate(double M_true, double M_meas, double T_s);
void isometric_step(double fit0, double M0, double a, double h, double fit_min,
                    double T_fat, double T_rec, double gain, double T_s, double *fit,
                    double *M_meas);
double quadratic_lag_step(double M0, double u0, double u_mid, double u1, double h,
                          double T_s);
void isometric_fitness(double a, double fit_min, double T_fat, double T_rec, double *k,
                       double *fit_inf);
double sinusoid_lag(double t, double t0, double M0, double c, double b, double Omega,
                    double T_s);

/* numerics */
void hermite(double s, double h, double y0, double y1, double d0, double d1, double *y,
             double *dy);
/* Root of fun(x, ctx) in [lo, hi]; tol as the Python default 1e-13. */
double regula_falsi(double (*fun)(double, void *), void *ctx, double lo, double hi,
                    double f_lo, double f_hi, double tol);

#endif
