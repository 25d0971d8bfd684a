/* -*- c++ -*- ----------------------------------------------------------
   pair_style marshall: the Marshall-Li adhesive contact model of
   Ruan & Li, PRE 106, 034905 (2022), App. A (JKR normal force through the
   current contact radius, Marshall's normal damping, sliding, rolling and
   twisting spring-dashpot-sliders).  Doc page: docs/pair_marshall.md
------------------------------------------------------------------------- */

#ifdef PAIR_CLASS
// clang-format off
PairStyle(marshall,PairMarshall);
// clang-format on
#else

#ifndef LMP_PAIR_MARSHALL_H
#define LMP_PAIR_MARSHALL_H

#include "marshall_law.h"
#include "pair.h"

namespace MarshallLaw {
struct Lanes;
}

namespace LAMMPS_NS {

class PairMarshall : public Pair {
 public:
  PairMarshall(class LAMMPS *);
  ~PairMarshall() override;
  void compute(int, int) override;
  void settings(int, char **) override;
  void coeff(int, char **) override;
  void init_style() override;
  double init_one(int, int) override;
  double single(int, int, int, int, double, double, double, double &) override;
  double memory_usage() override;
  void write_restart(FILE *) override;
  void read_restart(FILE *) override;
  // identity: both atoms of a contact hold the lower-ID atom's view (FixMarshallHistory)
  void transfer_history(double *source, double *target, int, int) override
  {
    for (int q = 0; q < MarshallLaw::NHIST; q++) target[q] = source[q];
  }

  // material of type i against a wall of material `wall` (fix wall/marshall)
  MarshallLaw::Material wall_material(int itype, const double *wall) const;
  int type_is_set(int itype) const { return typeset[itype]; }
  // per-type parameters: E, nu, gamma, e, mu, theta_crit, eta_t, eta_r
  enum { P_E, P_NU, P_GAMMA, P_E_REST, P_MU, P_THETA, P_ETA_T, P_ETA_R, NPARAM };
  const double *type_params(int itype) const { return param[itype]; }
  static void parse_material(class LAMMPS *, const char *who, int narg, char **arg, double *p, int *given);

 protected:
  double **param;                    // per type (from pair_coeff I I)
  int *typeset;
  MarshallLaw::Material **mat;       // per type pair
  double **pp_param;                 // explicit I J coefficients, NPARAM per pair, as pairs
  double *maxrad;                    // largest radius per type [m]
  double **dcmax;                    // largest pull-off distance delta_C per type pair [m]
  class FixMarshallHistory *hist;
  MarshallLaw::Lanes *lanes;         // the batch of contacts evaluated in SIMD lanes
  const double *find_history(int i, int j) const;

  void allocate();
  MarshallLaw::Material mix(const double *pi, const double *pj) const;
};

}    // namespace LAMMPS_NS

#endif
#endif
