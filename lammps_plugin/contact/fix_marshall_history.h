/* -*- c++ -*- ----------------------------------------------------------
   Internal fix of pair_style marshall: per-atom contact histories.
   Each contact is stored once, on the atom with the lower ID, keyed by the
   partner's ID, so it survives neighbor-list rebuilds, atom sorting and
   write_restart/read_restart.  Not meant to be used in an input deck.
------------------------------------------------------------------------- */

#ifdef FIX_CLASS
// clang-format off
FixStyle(MARSHALL/HISTORY,FixMarshallHistory);
// clang-format on
#else

#ifndef LMP_FIX_MARSHALL_HISTORY_H
#define LMP_FIX_MARSHALL_HISTORY_H

#include "fix.h"

namespace LAMMPS_NS {

class FixMarshallHistory : public Fix {
 public:
  static constexpr int MAXPARTNER = 24;    // contacts stored per atom
  static constexpr int NHIST_ = 20;        // = MarshallLaw::NHIST (checked in the .cpp)

  FixMarshallHistory(class LAMMPS *, int, char **);
  ~FixMarshallHistory() override;
  int setmask() override;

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

  // slot of the contact of local atom i with atom ID `partner`; -1 if none
  int index(int i, tagint partner) const
  {
    const tagint *pi = this->partner[i];
    for (int k = 0; k < npartner[i]; k++)
      if (pi[k] == partner) return k;
    return -1;
  }
  double *history(int i, int k) { return values[i] + k * NHIST_; }
  // new zeroed history in a new slot of atom i; returns the slot
  int create(int i, tagint partner, int stamp);
  // drop every contact whose stamp differs from `stamp` (not seen in this force call)
  void purge(int nlocal, int stamp);

  int *npartner;        // contacts stored on each atom
  tagint **partner;     // partner IDs
  int **stamp;          // force call in which the contact was last computed
  double **values;      // MAXPARTNER * NHIST history values
};

}    // namespace LAMMPS_NS

#endif
#endif
