/* -*- c++ -*- ----------------------------------------------------------
   fix centripetal: a constant centripetal acceleration toward a point, the load that packs an
   agglomerate (paper Sec. II E).  Doc page: docs/fix_centripetal.md
------------------------------------------------------------------------- */

#ifdef FIX_CLASS
// clang-format off
FixStyle(centripetal,FixCentripetal);
// clang-format on
#else

#ifndef LMP_FIX_CENTRIPETAL_H
#define LMP_FIX_CENTRIPETAL_H

#include "fix.h"

namespace LAMMPS_NS {

class FixCentripetal : public Fix {
 public:
  FixCentripetal(class LAMMPS *, int, char **);
  int setmask() override;
  void setup(int) override;
  void post_force(int) override;
  double compute_scalar() override;

 protected:
  double accel;          // magnitude of the acceleration toward the centre [m/s^2]
  double centre[3];      // the point the group is pulled toward [m]
  double energy_now;     // this rank's potential energy sum m a |r - c| [J], last post_force
  int reduced;           // 1 once energy_all holds this force call's sum
  double energy_all;     // summed over all ranks [J]
};

}    // namespace LAMMPS_NS

#endif
#endif
