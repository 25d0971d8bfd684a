/* -*- c++ -*- ----------------------------------------------------------
   fix wall/marshall: a flat wall z = z0 with the Marshall-Li contact model of
   pair_style marshall, as the limit of a sphere of infinite radius and mass
   (R = r_i, M = m_i).  Doc page: docs/fix_wall_marshall.md
------------------------------------------------------------------------- */

#ifdef FIX_CLASS
// clang-format off
FixStyle(wall/marshall,FixWallMarshall);
// clang-format on
#else

#ifndef LMP_FIX_WALL_MARSHALL_H
#define LMP_FIX_WALL_MARSHALL_H

#include "fix.h"
#include "marshall_law.h"

namespace LAMMPS_NS {

class FixWallMarshall : public Fix {
 public:
  FixWallMarshall(class LAMMPS *, int, char **);
  ~FixWallMarshall() override;
  int setmask() override;
  void init() override;
  void setup(int) override;
  void post_force(int) override;
  double compute_scalar() override;
  double compute_vector(int) override;

  void grow_arrays(int) override;
  void copy_arrays(int, int, int) override;
  void set_arrays(int) override;
  int pack_exchange(int, double *) override;
  int unpack_exchange(int, double *) override;
  int pack_restart(int, double *) override;
  void unpack_restart(int, int) override;
  int size_restart(int) override;
  int maxsize_restart() override;
  double memory_usage() override;

 protected:
  double z0;                          // wall plane z = z0 [m]; particles live above it
  double wparam[8];                   // wall material (PairMarshall's parameter order)
  int wgiven[8];                      // which ones the fix command set (others: the particle's)
  MarshallLaw::Material *mat;         // per particle type
  int *incontact;                     // 1 while the atom holds a wall contact
  double **whist;                     // wall contact history, NHIST per atom
  int ncontact_now;                   // this rank's contacts and force, last post_force
  double fz_now;
  int reduced;                        // 1 once total[] holds this force call's sums
  double total[2];                    // contacts, F_z [N] summed over all ranks
  void reduce();
};

}    // namespace LAMMPS_NS

#endif
#endif
