/* The Marshall-Li contact law of marshall_law.h, evaluated for a batch of adhesive (JKR)
   contacts at once in SIMD lanes: pair_style marshall's compute() collects its live
   contacts into a structure of arrays (Lanes), evaluates them with lanes_contact() -- LANE_W
   contacts at a time in GCC/Clang vector types (AVX2: 4 doubles), the branches of the scalar
   law as selects -- and writes forces and histories back.  (GCC 12 does not auto-vectorize
   the same loop written on scalars, `#pragma omp simd` or not.)

   The equations are those of MarshallLaw::contact() (Ruan & Li, PRE 106, 034905 (2022),
   App. A; Eq. (A1) for F_ne), term by term and in the same order, SI units.  Two things
   differ, both inside the scalar law's own tolerance:
   - the JKR inversion runs a fixed NEWTON_STEPS Newton steps from the last step's
     sqrt(a/a0) (the scalar one stops at a step below 7e-7 s); a lane whose last step is
     still above that tolerance, or that reached the release point's floor S_MIN, is marked
     `redo` and the caller evaluates that contact with the scalar law instead (new contacts,
     whose start is a formula, and contacts next to release, where Newton is slow).
   - the batch is padded to a multiple of LANE_PAD with copies of its last contact, so that
     every contact goes through the same vector code (no scalar remainder loop whose
     rounding could differ): a contact's result does not depend on its place in a batch,
     hence not on the number of MPI ranks either.

   Only the JKR branch (gamma > 0) is here: Hertz contacts (gamma = 0) and evaluations
   without a history update (setup, single()) take the scalar law.                       */

#ifndef LMP_MARSHALL_LANES_H
#define LMP_MARSHALL_LANES_H

#include "marshall_law.h"

#include <cmath>
#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace MarshallLaw {

static constexpr int LANES_MAX = 32;      // contacts per batch (the batch: 13 kB, in L1)
static constexpr int LANE_PAD = 8;        // batch rounded up to this (AVX-512 width)
static constexpr int NEWTON_STEPS = 3;    // warm-started: 2-3 reach 7e-7 s in a packed bed

struct alignas(64) Lanes {
  // inputs: x_a - x_b [m], its square [m^2], r_a + r_b, r_a, r_b [m], v_a - v_b [m/s],
  // angular velocities [rad/s]
  double d0[LANES_MAX], d1[LANES_MAX], d2[LANES_MAX], rsq[LANES_MAX];
  double radsum[LANES_MAX], rada[LANES_MAX], radb[LANES_MAX];
  double v0[LANES_MAX], v1[LANES_MAX], v2[LANES_MAX];
  double wa0[LANES_MAX], wa1[LANES_MAX], wa2[LANES_MAX], wb0[LANES_MAX], wb1[LANES_MAX], wb2[LANES_MAX];
  // history (in and out): xi_T [m], xi_R [m], twist [rad], sqrt(a/a0)
  double xt0[LANES_MAX], xt1[LANES_MAX], xt2[LANES_MAX], xr0[LANES_MAX], xr1[LANES_MAX], xr2[LANES_MAX];
  double tw[LANES_MAX], s[LANES_MAX];
  // history constants (marshall_law.h H_FC ... H_RINV) and the pair's material
  double FC[LANES_MAX], a0[LANES_MAX], cinv[LANES_MAX], eta0[LANES_MAX], R[LANES_MAX], Rinv[LANES_MAX];
  double G[LANES_MAX], mu[LANES_MAX], theta[LANES_MAX], rt[LANES_MAX], rr[LANES_MAX];
  // outputs: the contact's geometry as contact() takes it (unit normal from b to a, overlap,
  // centre-to-contact-plane distances [m]), force on a [N], torques on a and b [N m];
  // gone = 1: released (delta < -delta_C), redo = 1: evaluate with contact()
  double n0[LANES_MAX], n1[LANES_MAX], n2[LANES_MAX], delta[LANES_MAX], ra[LANES_MAX], rb[LANES_MAX];
  double fa0[LANES_MAX], fa1[LANES_MAX], fa2[LANES_MAX];
  double ta0[LANES_MAX], ta1[LANES_MAX], ta2[LANES_MAX], tb0[LANES_MAX], tb1[LANES_MAX], tb2[LANES_MAX];
  double gone[LANES_MAX];
  double redo[LANES_MAX];

  // lane l: the pair's separation del = x_a - x_b, rsq = |del|^2, radii, v_a - v_b, spins,
  // and the history h (NHIST doubles) of a JKR contact
  inline void load(int l, const Material &m, const double *del, double rsq_, double ra_, double rb_,
                   const double *vrel, const double *wa, const double *wb, const double *h)
  {
    d0[l] = del[0]; d1[l] = del[1]; d2[l] = del[2]; rsq[l] = rsq_;
    radsum[l] = ra_ + rb_; rada[l] = ra_; radb[l] = rb_;
    v0[l] = vrel[0]; v1[l] = vrel[1]; v2[l] = vrel[2];
    wa0[l] = wa[0]; wa1[l] = wa[1]; wa2[l] = wa[2]; wb0[l] = wb[0]; wb1[l] = wb[1]; wb2[l] = wb[2];
    xt0[l] = h[H_XIT]; xt1[l] = h[H_XIT + 1]; xt2[l] = h[H_XIT + 2];
    xr0[l] = h[H_XIR]; xr1[l] = h[H_XIR + 1]; xr2[l] = h[H_XIR + 2];
    tw[l] = h[H_TWIST]; s[l] = h[H_S];
    FC[l] = h[H_FC]; a0[l] = h[H_A0]; cinv[l] = h[H_CINV]; eta0[l] = h[H_ETA0]; R[l] = h[H_R];
    Rinv[l] = h[H_RINV];
    G[l] = m.Gstar; mu[l] = m.mu; theta[l] = m.theta_crit; rt[l] = m.ratio_t; rr[l] = m.ratio_r;
  }

  // copies of lane `from` into lanes [from + 1, to): the padding
  inline void pad(int from, int to)
  {
    double *cols[] = {d0, d1, d2, rsq, radsum, rada, radb, v0, v1, v2, wa0, wa1, wa2, wb0, wb1, wb2, xt0,
                      xt1, xt2, xr0, xr1, xr2, tw, s, FC, a0, cinv, eta0, R, Rinv, G, mu, theta, rt, rr};
    for (double *c : cols)
      for (int l = from + 1; l < to; l++) c[l] = c[from];
  }

  // the updated history of lane l into h
  inline void store_history(int l, double *h) const
  {
    h[H_XIT] = xt0[l]; h[H_XIT + 1] = xt1[l]; h[H_XIT + 2] = xt2[l];
    h[H_XIR] = xr0[l]; h[H_XIR + 1] = xr1[l]; h[H_XIR + 2] = xr2[l];
    h[H_TWIST] = tw[l]; h[H_S] = s[l];
  }
};

/* The lanes: GCC/Clang vector extensions, LANE_W doubles wide (AVX2: 4).  Comparisons
   give masks (all bits set where true), `m ? x : y` selects lane by lane. */
static constexpr int LANE_W = 4;
typedef double vd __attribute__((vector_size(8 * LANE_W)));
typedef long long vm __attribute__((vector_size(8 * LANE_W)));

inline vd vload(const double *p)
{
  vd x;
  __builtin_memcpy(&x, p, sizeof(x));
  return x;
}
inline void vstore(double *p, vd x) { __builtin_memcpy(p, &x, sizeof(x)); }
inline vd vsplat(double a) { return vd{} + a; }
inline vd vsqrt(vd x)
{
#if defined(__AVX__)
  return (vd) _mm256_sqrt_pd((__m256d) x);
#else
  for (int k = 0; k < LANE_W; k++) x[k] = std::sqrt(x[k]);
  return x;
#endif
}
inline vd vabs(vd x) { return x < 0.0 ? -x : x; }
inline bool vany(vm m)
{
  long long r = 0;
  for (int k = 0; k < LANE_W; k++) r |= m[k];
  return r != 0;
}

/* rotate_into_plane() of marshall_law.h, lane by lane: xi onto the plane normal to n, its
   length kept (series of 1/sqrt(1 - x) for x < 1e-4, zero for x >= 1) */
inline void lane_rotate(vd &x0, vd &x1, vd &x2, vd n0, vd n1, vd n2)
{
  const vd one = vsplat(1.0), zero = vsplat(0.0);
  const vd mag0 = x0 * x0 + x1 * x1 + x2 * x2;
  const vd p = x0 * n0 + x1 * n1 + x2 * n2;
  const vd x = mag0 > 0.0 ? p * p / (mag0 > 0.0 ? mag0 : one) : zero;
  vd f = one + x * (0.5 + 0.375 * x);
  const vm far = x >= 1e-4;
  if (vany(far)) f = far ? (x < 1.0 ? one / vsqrt(x < 1.0 ? one - x : one) : zero) : f;
  x0 = (x0 - p * n0) * f;
  x1 = (x1 - p * n1) * f;
  x2 = (x2 - p * n2) * f;
}

/* contact() of marshall_law.h with update = true on lanes [0, count), count a multiple of
   LANE_PAD; every lane a JKR contact (FC > 0).  Writes its geometry, whether it is released
   (gone), the forces and torques, the updated history, and redo (1: evaluate this contact
   with contact()); a released lane's other outputs are finite and meaningless. */
inline void lanes_contact(Lanes &L, int count, double dt)
{
  static_assert(LANE_PAD % LANE_W == 0 && LANES_MAX % LANE_PAD == 0, "lane widths");
  const vd one = vsplat(1.0), zero = vsplat(0.0);
  for (int l = 0; l < count; l += LANE_W) {
    // geometry, as pair marshall's scalar path computes it
    const vd r = vsqrt(vload(L.rsq + l));
    const vd rinv = one / r;
    const vd n0 = vload(L.d0 + l) * rinv, n1 = vload(L.d1 + l) * rinv, n2 = vload(L.d2 + l) * rinv;
    const vd delta = vload(L.radsum + l) - r;
    const vd ra = vload(L.rada + l) - 0.5 * delta, rb = vload(L.radb + l) - 0.5 * delta;
    vstore(L.n0 + l, n0);
    vstore(L.n1 + l, n1);
    vstore(L.n2 + l, n2);
    vstore(L.delta + l, delta);
    vstore(L.ra + l, ra);
    vstore(L.rb + l, rb);

    // JKR inversion, Eq. (A1): 2 s^4 - 4/3 s = c, s = sqrt(a/a0), from the last step's s
    const vd c = delta * vload(L.cinv + l);
    vstore(L.gone + l, c < -1.0 / SIX13 ? one : zero);    // released: delta < -delta_C
    const vd s_in = vload(L.s + l);
    const vd guess = vsqrt(vsqrt((c > 0.0 ? c : zero) * 0.5 + 1.0)) + 0.5;
    vd s = s_in > S_MIN * 1.0000001 ? s_in : guess;
    vd step = zero;
    vm floor = c <= -1.0 / SIX13;
    for (int it = 0; it < NEWTON_STEPS; it++) {
      const vd s3 = s * s * s;
      const vd f = 2.0 * s3 * s - (4.0 / 3.0) * s - c;
      const vd fp = 8.0 * s3 - (4.0 / 3.0);
      vd st = fp > 0.0 ? f / (fp > 0.0 ? fp : one) : -2.0 * s;
      st = st < -2.0 * s ? -2.0 * s : st;
      const vd sn = s - st;
      floor = floor | (sn < S_MIN);
      s = floor ? vsplat(S_MIN) : sn;
      step = st;
    }
    vstore(L.redo + l, (floor | (vabs(step) >= 7e-7 * s)) ? one : zero);

    const vd FC = vload(L.FC + l), R = vload(L.R + l);
    const vd ahat = s * s;
    const vd a = ahat * vload(L.a0 + l);
    const vd Fne = 4.0 * FC * (ahat * ahat * ahat - ahat * s);
    const vd etaN = vload(L.eta0 + l) * s;
    const vd vr0 = vload(L.v0 + l), vr1 = vload(L.v1 + l), vr2 = vload(L.v2 + l);
    const vd vn = vr0 * n0 + vr1 * n1 + vr2 * n2;
    const vd Fn = Fne - etaN * vn;

    // sliding
    const vd wa0 = vload(L.wa0 + l), wa1 = vload(L.wa1 + l), wa2 = vload(L.wa2 + l);
    const vd wb0 = vload(L.wb0 + l), wb1 = vload(L.wb1 + l), wb2 = vload(L.wb2 + l);
    const vd ws0 = ra * wa0 + rb * wb0, ws1 = ra * wa1 + rb * wb1, ws2 = ra * wa2 + rb * wb2;
    const vd vt0 = vr0 - vn * n0 - (ws1 * n2 - ws2 * n1);
    const vd vt1 = vr1 - vn * n1 - (ws2 * n0 - ws0 * n2);
    const vd vt2 = vr2 - vn * n2 - (ws0 * n1 - ws1 * n0);
    vd xt0 = vload(L.xt0 + l), xt1 = vload(L.xt1 + l), xt2 = vload(L.xt2 + l);
    lane_rotate(xt0, xt1, xt2, n0, n1, n2);
    xt0 += vt0 * dt;
    xt1 += vt1 * dt;
    xt2 += vt2 * dt;
    const vd kT = 8.0 * vload(L.G + l) * a;
    const vd etaT = vload(L.rt + l) * etaN;
    vd Ft0 = -kT * xt0 - etaT * vt0, Ft1 = -kT * xt1 - etaT * vt1, Ft2 = -kT * xt2 - etaT * vt2;
    const vd Fscrit = vload(L.mu + l) * vabs(Fne + 2.0 * FC);
    const vd ft2 = Ft0 * Ft0 + Ft1 * Ft1 + Ft2 * Ft2;
    const vm slide = ft2 > Fscrit * Fscrit;
    if (vany(slide)) {    // the slider: only where some lane slips
      const vd fs = slide ? Fscrit / vsqrt(slide ? ft2 : one) : one;
      const vd ikT = one / kT;    // a > 0 on the JKR branch
      Ft0 *= fs;
      Ft1 *= fs;
      Ft2 *= fs;
      xt0 = slide ? -(Ft0 + etaT * vt0) * ikT : xt0;
      xt1 = slide ? -(Ft1 + etaT * vt1) * ikT : xt1;
      xt2 = slide ? -(Ft2 + etaT * vt2) * ikT : xt2;
    }

    // rolling
    const vd wr0 = wa0 - wb0, wr1 = wa1 - wb1, wr2 = wa2 - wb2;
    const vd vl0 = R * (wr1 * n2 - wr2 * n1), vl1 = R * (wr2 * n0 - wr0 * n2), vl2 = R * (wr0 * n1 - wr1 * n0);
    vd xr0 = vload(L.xr0 + l), xr1 = vload(L.xr1 + l), xr2 = vload(L.xr2 + l);
    lane_rotate(xr0, xr1, xr2, n0, n1, n2);
    xr0 += vl0 * dt;
    xr1 += vl1 * dt;
    xr2 += vl2 * dt;
    const vd kR = 4.0 * FC * s * s * s;
    const vd kRf = kR * vload(L.Rinv + l);
    const vd etaR = vload(L.rr + l) * etaN;
    vd Fr0 = -kRf * xr0 - etaR * vl0, Fr1 = -kRf * xr1 - etaR * vl1, Fr2 = -kRf * xr2 - etaR * vl2;
    const vd Frcrit = kR * vload(L.theta + l);
    const vd fr2 = Fr0 * Fr0 + Fr1 * Fr1 + Fr2 * Fr2;
    const vm roll = fr2 > Frcrit * Frcrit;
    if (vany(roll)) {
      const vd fq = roll ? Frcrit / vsqrt(roll ? fr2 : one) : one;
      const vd ikRf = R / kR;
      Fr0 *= fq;
      Fr1 *= fq;
      Fr2 *= fq;
      xr0 = roll ? -(Fr0 + etaR * vl0) * ikRf : xr0;
      xr1 = roll ? -(Fr1 + etaR * vl1) * ikRf : xr1;
      xr2 = roll ? -(Fr2 + etaR * vl2) * ikRf : xr2;
    }

    // twisting
    const vd wtw = wr0 * n0 + wr1 * n1 + wr2 * n2;
    vd twist = vload(L.tw + l) + wtw * dt;
    const vd kQ = 0.5 * kT * a * a, etaQ = 0.5 * etaT * a * a;
    vd Mq = -kQ * twist - etaQ * wtw;
    const vd Mqcrit = 3.0 * M_PI * a / 16.0 * Fscrit;
    const vm spin = vabs(Mq) > Mqcrit;
    if (vany(spin)) {
      Mq = spin ? (Mq > 0.0 ? Mqcrit : -Mqcrit) : Mq;
      twist = spin ? -(Mq + etaQ * wtw) / kQ : twist;
    }

    // forces and torques
    const vd nf0 = n1 * Ft2 - n2 * Ft1, nf1 = n2 * Ft0 - n0 * Ft2, nf2 = n0 * Ft1 - n1 * Ft0;
    const vd nr0 = n1 * Fr2 - n2 * Fr1, nr1 = n2 * Fr0 - n0 * Fr2, nr2 = n0 * Fr1 - n1 * Fr0;
    vstore(L.fa0 + l, Fn * n0 + Ft0);
    vstore(L.fa1 + l, Fn * n1 + Ft1);
    vstore(L.fa2 + l, Fn * n2 + Ft2);
    vstore(L.ta0 + l, -ra * nf0 + R * nr0 + Mq * n0);
    vstore(L.ta1 + l, -ra * nf1 + R * nr1 + Mq * n1);
    vstore(L.ta2 + l, -ra * nf2 + R * nr2 + Mq * n2);
    vstore(L.tb0 + l, -rb * nf0 - R * nr0 - Mq * n0);
    vstore(L.tb1 + l, -rb * nf1 - R * nr1 - Mq * n1);
    vstore(L.tb2 + l, -rb * nf2 - R * nr2 - Mq * n2);
    vstore(L.xt0 + l, xt0);
    vstore(L.xt1 + l, xt1);
    vstore(L.xt2 + l, xt2);
    vstore(L.xr0 + l, xr0);
    vstore(L.xr1 + l, xr1);
    vstore(L.xr2 + l, xr2);
    vstore(L.tw + l, twist);
    vstore(L.s + l, s);
  }
}

}    // namespace MarshallLaw

#endif
