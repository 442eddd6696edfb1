/* nrm_lumbar_physics.c -- nrm_lumbar_physics.py in C, function by function
 * (see nrm_lumbar_physics.h and the docstrings of the Python module). */
#include "nrm_lumbar_physics.h"

#include <math.h>

/* --- mechanics --------------------------------------------------------- */

double load_moment(double m, double r_load, double g) { return r_load * m * g; }

double trunk_acceleration(double M_m, double M_load, double M_ext, double Theta) {
    return (M_m - M_load - M_ext) / Theta;
}

void reference_motion(double t, double A0, double A1, double Omega, double *phi,
                      double *omega, double *alpha, double *jerk) {
    double s = sin(Omega * t), c = cos(Omega * t);
    *phi = A0 + A1 * s;
    *omega = A1 * Omega * c;
    *alpha = -A1 * Omega * Omega * s;
    *jerk = -A1 * Omega * Omega * Omega * c;
}

/* --- muscle ------------------------------------------------------------ */

double muscle_length(double phi, double r_L, double l0) { return l0 - r_L * phi; }

double force_length(double phi, double r_L, double l0, double l_opt, double epsilon) {
    double x = (muscle_length(phi, r_L, l0) / l_opt - 1.0) / epsilon;
    return exp(-x * x);
}

double force_length_slope(double phi, double r_L, double l0, double l_opt, double epsilon) {
    double x = (muscle_length(phi, r_L, l0) / l_opt - 1.0) / epsilon;
    return 2.0 * x * exp(-x * x) * r_L / (l_opt * epsilon);
}

double force_velocity(double omega, double r_L, double v_m, double a0, double a1,
                      double a2, double a3) {
    return a0 + a1 * atan(a2 * r_L * omega / v_m + a3);
}

double force_velocity_slope(double omega, double r_L, double v_m, double a0, double a1,
                            double a2, double a3) {
    double u = a2 * r_L * omega / v_m + a3;
    (void)a0;
    return a1 * a2 * r_L / v_m / (1.0 + u * u);
}

double muscle_moment(double M_max, double a, double fit, double f_fl, double f_fv) {
    return M_max * a * fit * f_fl * f_fv;
}

double fitness_rate(double fit, double a, double fit_min, double T_fat, double T_rec) {
    return (fit_min - fit) * a / T_fat + (1.0 - fit) * (1.0 - a) / T_rec;
}

double inverse_fitness_rate(double fit, double f_fat, double fit_min, double T_fat,
                            double T_rec) {
    double a = f_fat / fit;
    if (a > 1.0) a = 1.0;
    else if (a < 0.0) a = 0.0;
    return (fit_min - fit) * a / T_fat + (1.0 - fit) * (1.0 - a) / T_rec;
}

double required_f_fat(double alpha, double M_resist, double Theta, double M_max,
                      double f_fl, double f_fv) {
    return (Theta * alpha + M_resist) / (M_max * f_fl * f_fv);
}

/* --- measurement ------------------------------------------------------- */

double sensor_rate(double M_true, double M_meas, double T_s) { return (M_true - M_meas) / T_s; }

static double _exp_difference(double k, double T_s, double h) {
    double c = 1.0 / T_s - k, x = c * h;
    if (fabs(x) < 1e-12) return h * exp(-k * h);
    if (x > 0.0) return exp(-k * h) * (-expm1(-x)) / c;
    return exp(-h / T_s) * expm1(x) / c;
}

void isometric_step(double fit0, double M0, double a, double h, double fit_min,
                    double T_fat, double T_rec, double gain, double T_s, double *fit,
                    double *M_meas) {
    double k, fit_inf, d, G;
    isometric_fitness(a, fit_min, T_fat, T_rec, &k, &fit_inf);
    d = fit0 - fit_inf;
    *fit = fit_inf + d * exp(-k * h);
    G = gain * a;
    *M_meas = (M0 * exp(-h / T_s) + G * fit_inf * (-expm1(-h / T_s))
               + G * d / T_s * _exp_difference(k, T_s, h));
}

double quadratic_lag_step(double M0, double u0, double u_mid, double u1, double h,
                          double T_s) {
    double c = 2.0 * (u0 - 2.0 * u_mid + u1) / (h * h);
    double b = (u1 - u0) / h - c * h;
    double E = exp(-h / T_s);
    double p0 = u0 - T_s * b + 2.0 * T_s * T_s * c;
    double p1 = u1 - T_s * (b + 2.0 * c * h) + 2.0 * T_s * T_s * c;
    return p1 + (M0 - p0) * E;
}

void isometric_fitness(double a, double fit_min, double T_fat, double T_rec, double *k,
                       double *fit_inf) {
    *k = a / T_fat + (1.0 - a) / T_rec;
    *fit_inf = (a * fit_min / T_fat + (1.0 - a) / T_rec) / *k;
}

static double particular(double tt, double c, double b, double Omega, double w, double den) {
    return c + b * (sin(Omega * tt) - w * cos(Omega * tt)) / den;
}

double sinusoid_lag(double t, double t0, double M0, double c, double b, double Omega,
                    double T_s) {
    double w = Omega * T_s, den = 1.0 + w * w;
    return particular(t, c, b, Omega, w, den)
           + (M0 - particular(t0, c, b, Omega, w, den)) * exp(-(t - t0) / T_s);
}

/* --- numerics ---------------------------------------------------------- */

void hermite(double s, double h, double y0, double y1, double d0, double d1, double *y,
             double *dy) {
    double s2 = s * s, s3 = s2 * s;
    *y = ((2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * h * d0
          + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * h * d1);
    *dy = ((6.0 * s2 - 6.0 * s) * (y0 - y1) / h + (3.0 * s2 - 4.0 * s + 1.0) * d0
           + (3.0 * s2 - 2.0 * s) * d1);
}

double regula_falsi(double (*fun)(double, void *), void *ctx, double lo, double hi,
                    double f_lo, double f_hi, double tol) {
    int side = 0, i;
    double x = hi;
    if (f_lo == 0.0) return lo;
    if (f_hi == 0.0) return hi;
    for (i = 0; i < 200; i++) {
        double f;
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
        f = fun(x, ctx);
        if (f == 0.0) return x;
        if ((f > 0.0) == (f_hi > 0.0)) {
            hi = x; f_hi = f;
            if (side == 1) f_lo *= 0.5;
            side = 1;
        } else {
            lo = x; f_lo = f;
            if (side == -1) f_hi *= 0.5;
            side = -1;
        }
        if (hi - lo < tol * fmax(1.0, fabs(x))) break;
    }
    return x;
}
