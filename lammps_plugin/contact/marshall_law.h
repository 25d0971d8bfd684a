/* Marshall-Li adhesive contact law (Ruan & Li, PRE 106, 034905 (2022), App. A;
   Marshall, J. Comput. Phys. 228, 1541 (2009); Li & Marshall, J. Comput. Phys. 225,
   1980 (2007)).  Pure functions shared by pair_style marshall and fix wall/marshall.
   SI units throughout.  A wall is the limit r_j -> inf, m_j -> inf, omega_j = 0.        */

#ifndef LMP_MARSHALL_LAW_H
#define LMP_MARSHALL_LAW_H

#include <cmath>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

namespace MarshallLaw {

/* Denormals are zero inside the plugin's own arithmetic (x86 MXCSR FTZ + DAZ), and only there.
   A particle resting alone on the wall, or a pair at rest, relaxes exponentially toward the
   exact JKR equilibrium with nothing to perturb it, so its velocity, spin and force decay
   into the denormal range (< 2.2e-308) after some 1e5 damping times (~50 ms here), where
   arithmetic can cost up to ~100 times more: measured, with no flushing the step time of a
   neutral impact rose from 2.3 to 8.7 us after 55 ms, 85 % of it in nve/sphere and the wall.
   Such values are zero for any SI quantity of this model.  With denormal inputs read as 0
   (DAZ) and results flushed to 0 (FTZ) the forces, torques and histories the plugin writes
   are never denormal, so the velocities nve/sphere integrates from them stop decaying at a
   tiny normal value.  Measured at the end of the 85 ms neutral impact: no denormal v, omega,
   f or torque; 10 resting spheres roll (v = r omega) at ~1e-300 m/s with exactly zero force
   and torque in x and y, and nve/sphere's position increments dt v of these 20 velocity
   components are denormal products (x stays unchanged) in the host's IEEE arithmetic: ~4 %
   of a late step, ~5 % of the whole run, nothing in its first 2 ms (driver/bench_contact.py
   --against, --late-ab); flushing on the whole thread, as before, hid them.

   The mode is the calling thread's, shared with everything else in the process (LAMMPS's
   other styles, Python, numpy, the numba BEM of a fix external callback), so it is set on
   entry to each plugin function that computes (PairMarshall::compute and single,
   FixWallMarshall::post_force) and restored on every exit, exceptions included: declare
   `MarshallLaw::FlushDenormals guard;` as the function's first statement.  The caller's
   MXCSR comes back exactly, status flags included: flags raised inside the plugin do not
   reach the caller (nothing reads them across such a call: numpy clears and checks its own
   around each operation), and keeping them would cost a second stmxcsr, which waits for the
   pipeline (11 ns a call measured, against ~1 ns for this guard; two calls a step).
   Without SSE (not x86) the guard does nothing: no flushing. */
class FlushDenormals {
 public:
#if defined(__SSE__)
  static constexpr unsigned int MODE = 0x8040u;    // FTZ (bit 15) | DAZ (bit 6)
  FlushDenormals() : saved(_mm_getcsr()) { _mm_setcsr(saved | MODE); }
  ~FlushDenormals() { _mm_setcsr(saved); }
#else
  FlushDenormals() {}
#endif
  FlushDenormals(const FlushDenormals &) = delete;
  FlushDenormals &operator=(const FlushDenormals &) = delete;

 private:
#if defined(__SSE__)
  const unsigned int saved;    // MXCSR on entry
#endif
};

static constexpr double SIX13 = 1.8171205928321397;    // 6^(1/3)
static constexpr double S_MIN = 0.5503212081491045;    // sqrt(a/a0) at delta = -delta_C: 6^(-1/3)

// per-contact state kept between steps (the contact history), 15 doubles
enum {
  H_XIT = 0,    // tangential spring displacement xi_T [m] (3)
  H_XIR = 3,    // rolling displacement xi_R [m] (3)
  H_TWIST = 6,  // twisting angle [rad]
  H_S = 7,      // sqrt(a/a0): warm start of the JKR inversion
  H_FC = 8,     // pull-off force F_C [N] (Eq. A2), fixed at creation
  H_A0 = 9,     // zero-load contact radius a0 [m]
  H_CINV = 10,  // 1 / (6^(1/3) delta_C) [1/m]: c = delta H_CINV in the JKR inversion
  H_ETA0 = 11,  // alpha_n sqrt(M 4/3 E* a0) [kg/s]: eta_N = H_ETA0 sqrt(a/a0)
  H_R = 12,     // effective radius R = r_a r_b / (r_a + r_b) [m] (r_a for the wall)
  H_RINV = 13,  // 1 / R [1/m]
  H_M = 14,     // effective mass M = m_a m_b / (m_a + m_b) [kg] (m_a for the wall)
  NHIST = 15
};
// version mark of the histories in restart files: a file of another layout is refused
static constexpr double HISTORY_FORMAT = 2.0e6 + NHIST;

// the forces of one contact evaluation, on body a (what compute pair/local reports)
struct Report {
  double Fn;       // normal force along n, repulsive > 0 [N]
  double Ft[3];    // tangential force [N]
  double Fr[3];    // rolling resistance force [N]
  double Mq;       // twisting moment [N m]
};

// material of a contact pair (mixed for unlike types / the wall)
struct Material {
  double Estar;       // effective Young's modulus E* [Pa] (Eq. A2)
  double Gstar;       // effective shear modulus G* [Pa] (Marshall 2009)
  double gamma;       // surface energy density gamma [J/m^2]
  double alpha;       // normal damping factor alpha_n(e) (Marshall 2009)
  double mu;          // friction factor mu_F
  double theta_crit;  // critical rolling angle: xi_crit = theta_crit * R [rad]
  double ratio_t;     // eta_T / eta_N
  double ratio_r;     // eta_R / eta_N
};

// JKR scales of Eq. (A2) for effective radius R [m]
struct Scales {
  double FC, a0, dC;
};

inline Scales jkr_scales(const Material &m, double R)
{
  Scales s{};
  if (m.gamma > 0.0) {
    s.FC = 3.0 * M_PI * m.gamma * R;
    s.a0 = std::cbrt(9.0 * M_PI * m.gamma * R * R / m.Estar);
    s.dC = s.a0 * s.a0 / (2.0 * SIX13 * R);
  } else {
    s.FC = s.a0 = s.dC = 0.0;
  }
  return s;
}

// the constants of a new contact, stored in its history (they never change: R, M are fixed)
inline void init_history(const Material &m, double R, double M, double *h)
{
  const Scales sc = jkr_scales(m, R);
  h[H_FC] = sc.FC;
  h[H_A0] = sc.a0;
  h[H_CINV] = sc.dC > 0.0 ? 1.0 / (SIX13 * sc.dC) : 0.0;
  h[H_ETA0] = m.alpha * std::sqrt(M * 4.0 / 3.0 * m.Estar * sc.a0);
  h[H_R] = R;
  h[H_RINV] = 1.0 / R;
  h[H_M] = M;
}

/* sqrt(a/a0) from delta/delta_C on the stable branch a/a0 >= 6^(-2/3):
   2 s^4 - 4/3 s = c is convex in s, so Newton from any start with
   f' > 0 lands above the root and then decreases monotonically onto it. */
inline double s_from_c(double c, double s)
{
  if (c <= -1.0 / SIX13) return S_MIN;
  if (!(s > S_MIN * 1.0000001)) s = std::sqrt(std::sqrt(std::fmax(c, 0.0) * 0.5 + 1.0)) + 0.5;
  for (int it = 0; it < 60; ++it) {
    const double s3 = s * s * s;
    const double f = 2.0 * s3 * s - (4.0 / 3.0) * s - c;
    const double fp = 8.0 * s3 - 4.0 / 3.0;
    double step = f / fp;
    if (step < -2.0 * s) step = -2.0 * s;    // f' tiny just above S_MIN: bounded jump up
    s -= step;
    if (s < S_MIN) return S_MIN;
    // quadratic convergence, error after a step ~ (f''/2f') step^2 < 2 step^2: a step of
    // 7e-7 s leaves < 1e-12 s, F to ~1e-11 F_C (near the release point, where f' -> 0 and
    // convergence is linear, ~7e-7 s: F to ~1e-5 F_C there).  From the last step's s a
    // contact closing at 0.05 m/s needs 2 iterations (the first one's step ~1e-3 s); with
    // 1e-7 s it took 3 (measured: 2.9 per call in a packed bed), 1/3 of the JKR inversion.
    if (std::fabs(step) < 7e-7 * s) break;
  }
  return s;
}

/* Marshall's alpha_n(e): restitution e of a Hertz collision with
   eta_n = alpha sqrt(M K_n), K_n = 4/3 E* a, is independent of speed; in units
   where delta'' = -delta^(3/2) - alpha delta^(1/4) delta', delta'(0) = 1. */
inline double restitution_of_alpha(double alpha)
{
  const double h = 2.0e-4;
  double x = 0.0, v = 1.0;
  auto acc = [alpha](double x_, double v_) {
    const double xp = x_ > 0.0 ? x_ : 0.0;
    return -xp * std::sqrt(xp) - alpha * std::sqrt(std::sqrt(xp)) * v_;
  };
  for (int it = 0; it < 1000000; ++it) {
    const double k1x = v, k1v = acc(x, v);
    const double k2x = v + 0.5 * h * k1v, k2v = acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v);
    const double k3x = v + 0.5 * h * k2v, k3v = acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v);
    const double k4x = v + h * k3v, k4v = acc(x + h * k3x, v + h * k3v);
    const double xn = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
    const double vn = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    if (xn < 0.0 && it > 0) {    // linear interpolation of the exit speed at x = 0
      const double w = x / (x - xn);
      return -(v + w * (vn - v));
    }
    x = xn;
    v = vn;
  }
  return 0.0;
}

inline double alpha_from_restitution(double e)
{
  // one bisection (~0.1 s) per distinct e per process
  static double cache_e[16], cache_alpha[16];
  static int ncache = 0;
  for (int k = 0; k < ncache; k++)
    if (cache_e[k] == e) return cache_alpha[k];
  if (e >= 1.0) return 0.0;
  double lo = 0.0, hi = 1.0;
  while (restitution_of_alpha(hi) > e) hi *= 2.0;
  for (int it = 0; it < 50; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (restitution_of_alpha(mid) > e) lo = mid; else hi = mid;
  }
  const double alpha = 0.5 * (lo + hi);
  if (ncache < 16) {
    cache_e[ncache] = e;
    cache_alpha[ncache++] = alpha;
  }
  return alpha;
}

inline void cross(const double *a, const double *b, double *c)
{
  c[0] = a[1] * b[2] - a[2] * b[1];
  c[1] = a[2] * b[0] - a[0] * b[2];
  c[2] = a[0] * b[1] - a[1] * b[0];
}

inline double dot(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// project a history vector onto the plane normal to n, keeping its length
inline void rotate_into_plane(double *xi, const double *n)
{
  const double mag0 = dot(xi, xi);
  if (mag0 == 0.0) return;
  const double p = dot(xi, n);
  const double x = p * p / mag0;    // sin^2 of the tilt out of the plane: ~1e-10 per step
  if (x >= 1.0) {
    for (int k = 0; k < 3; ++k) xi[k] = 0.0;
    return;
  }
  // length kept: factor 1/sqrt(1 - x), by its series while x is small (error < x^3)
  const double f = x < 1e-4 ? 1.0 + x * (0.5 + 0.375 * x) : 1.0 / std::sqrt(1.0 - x);
  for (int k = 0; k < 3; ++k) xi[k] = (xi[k] - p * n[k]) * f;
}

/* One contact between body a and body b (b may be the wall: wb = nullptr, rb = 0).
   n: unit normal from b to a; delta: overlap [m]; vrel = v_a - v_b [m/s]; ra, rb: distances
   from the centres to the contact plane [m]; wa, wb: angular velocities [rad/s]; dt [s].
   h: the contact history (NHIST doubles; R, M and the JKR scales set by init_history),
   its displacements advanced when `update` is true.
   Returns false (and touches nothing) if the contact is released (delta < -delta_C,
   or delta < 0 for Hertz).  Otherwise fills force on a (fa), torques on a and b, and the
   forces into *rep if given. */
inline bool contact(const Material &m, const double *n, double delta, const double *vrel, double ra,
                    double rb, const double *wa, const double *wb, double dt, bool update, double *h,
                    double *fa, double *ta, double *tb, Report *rep = nullptr)
{
  const double FC = h[H_FC], R = h[H_R];
  double a, Fne, etaN, s = h[H_S];
  if (FC > 0.0) {
    const double c = delta * h[H_CINV];
    if (c < -1.0 / SIX13) return false;    // delta < -delta_C
    s = s_from_c(c, s);
    const double ahat = s * s;
    a = ahat * h[H_A0];
    Fne = 4.0 * FC * (ahat * ahat * ahat - ahat * s);    // Eq. (A1), repulsive > 0
    etaN = h[H_ETA0] * s;    // alpha_n sqrt(M K_n), K_n = 4/3 E* a = 4/3 E* a0 (a/a0)
  } else {    // Hertz limit gamma = 0
    if (delta < 0.0) return false;
    a = std::sqrt(R * delta);
    Fne = 4.0 / 3.0 * m.Estar * a * a * a * h[H_RINV];
    etaN = m.alpha * std::sqrt(h[H_M] * 4.0 / 3.0 * m.Estar * a);
  }
  const double vn = dot(vrel, n);
  const double Fn = Fne - etaN * vn;    // along n, on a

  // sliding: spring-dashpot-slider, k_T = 8 G* a, limit mu_F |F_ne + 2 F_C|
  const double wb0[3] = {0.0, 0.0, 0.0};
  if (!wb) wb = wb0;
  double wsum[3], wxn[3], vt[3];
  for (int k = 0; k < 3; ++k) wsum[k] = ra * wa[k] + rb * wb[k];
  cross(wsum, n, wxn);
  for (int k = 0; k < 3; ++k) vt[k] = vrel[k] - vn * n[k] - wxn[k];
  double *xit = h + H_XIT;
  if (update) {
    rotate_into_plane(xit, n);
    for (int k = 0; k < 3; ++k) xit[k] += vt[k] * dt;
  }
  const double kT = 8.0 * m.Gstar * a;
  const double etaT = m.ratio_t * etaN;
  double Ft[3];
  for (int k = 0; k < 3; ++k) Ft[k] = -kT * xit[k] - etaT * vt[k];
  const double Fscrit = m.mu * std::fabs(Fne + 2.0 * FC);
  const double ft2 = dot(Ft, Ft);
  if (ft2 > Fscrit * Fscrit) {
    const double f = Fscrit / std::sqrt(ft2);
    const double ikT = kT > 0.0 ? 1.0 / kT : 0.0;
    for (int k = 0; k < 3; ++k) {
      Ft[k] *= f;
      if (update) xit[k] = -(Ft[k] + etaT * vt[k]) * ikT;
    }
  }

  // rolling: moment k_R xi_R, k_R = 4 F_C (a/a0)^(3/2), slip at |xi_R| = theta_crit R
  double wrel[3], vl[3];
  for (int k = 0; k < 3; ++k) wrel[k] = wa[k] - wb[k];
  cross(wrel, n, vl);
  for (int k = 0; k < 3; ++k) vl[k] *= R;
  double *xir = h + H_XIR;
  if (update) {
    rotate_into_plane(xir, n);
    for (int k = 0; k < 3; ++k) xir[k] += vl[k] * dt;
  }
  const double kR = FC > 0.0 ? 4.0 * FC * s * s * s : 0.0;    // [N], moment per displacement
  const double kRf = kR * h[H_RINV];                             // as a force spring [N/m]
  const double etaR = m.ratio_r * etaN;
  double Fr[3];
  for (int k = 0; k < 3; ++k) Fr[k] = -kRf * xir[k] - etaR * vl[k];
  const double Frcrit = kR * m.theta_crit;    // = k_R xi_crit / R
  const double fr2 = dot(Fr, Fr);
  if (fr2 > Frcrit * Frcrit) {
    const double f = Frcrit / std::sqrt(fr2);
    const double ikRf = kR > 0.0 ? R / kR : 0.0;
    for (int k = 0; k < 3; ++k) {
      Fr[k] *= f;
      if (update) xir[k] = -(Fr[k] + etaR * vl[k]) * ikRf;
    }
  }

  // twisting: k_Q = k_T a^2 / 2, eta_Q = eta_T a^2 / 2, limit (3 pi a / 16) F_s,crit
  const double wtw = dot(wrel, n);
  if (update) h[H_TWIST] += wtw * dt;
  const double kQ = 0.5 * kT * a * a, etaQ = 0.5 * etaT * a * a;
  double Mq = -kQ * h[H_TWIST] - etaQ * wtw;
  const double Mqcrit = 3.0 * M_PI * a / 16.0 * Fscrit;
  if (std::fabs(Mq) > Mqcrit) {
    Mq = Mq > 0.0 ? Mqcrit : -Mqcrit;
    if (update) h[H_TWIST] = kQ > 0.0 ? -(Mq + etaQ * wtw) / kQ : 0.0;
  }

  // forces and torques
  double nxft[3], nxfr[3];
  cross(n, Ft, nxft);
  cross(n, Fr, nxfr);
  for (int k = 0; k < 3; ++k) {
    fa[k] = Fn * n[k] + Ft[k];
    ta[k] = -ra * nxft[k] + R * nxfr[k] + Mq * n[k];
    tb[k] = -rb * nxft[k] - R * nxfr[k] - Mq * n[k];
  }
  h[H_S] = s;
  if (rep) {
    rep->Fn = Fn;
    for (int k = 0; k < 3; ++k) {
      rep->Ft[k] = Ft[k];
      rep->Fr[k] = Fr[k];
    }
    rep->Mq = Mq;
  }
  return true;
}

}    // namespace MarshallLaw

#endif
