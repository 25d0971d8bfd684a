/* -*- c++ -*- ----------------------------------------------------------
   Internal fix of pair_style marshall: its contact histories, kept the way LAMMPS's
   fix NEIGH_HISTORY keeps those of pair_style granular (src/fix_neigh_history.cpp).

   Between neighbor-list builds each history lives beside its pair in the list:
   firstflag[i][jj] / firstvalue[i][jj*NHIST] belong to the jj-th neighbour of atom i,
   ghosts included, in one contiguous buffer in list order, so the force loop reads
   them sequentially and any number of contacts per atom fits.

   At every re-neighboring (pre_exchange) the histories are copied into per-atom
   partner lists of both atoms of each contact: with newton_pair on, a ghost's lists go
   to its owner by reverse communication.  They then travel with the atoms (exchange
   between ranks, sorting, restart files) and are put back beside the new list's pairs
   in post_neighbor.  The orientation is canonical (a contact's vectors are those of the
   atom with the lower ID), so both atoms hold the same values (an identity history
   transfer, pair->nondefault_history_transfer).
   Not meant to be used in an input deck.
------------------------------------------------------------------------- */

#ifdef FIX_CLASS
// clang-format off
FixStyle(MARSHALL/HISTORY,FixMarshallHistory);
// clang-format on
#else

#ifndef LMP_FIX_MARSHALL_HISTORY_H
#define LMP_FIX_MARSHALL_HISTORY_H

#include "fix.h"

#include <memory>
#include <vector>

namespace LAMMPS_NS {

// arena of T in blocks that never move: pointers handed out stay valid until reset()
template <typename T> class MarshallArena {
 public:
  T *get(int n);
  void reset() { cur = used = 0; }
  double bytes() const;

 private:
  static constexpr int BLOCK = 1 << 16;
  std::vector<std::unique_ptr<T[]>> blocks;
  std::vector<int> caps;
  size_t cur = 0;
  int used = 0;
};

class FixMarshallHistory : public Fix {
 public:
  static constexpr int NHIST_ = 15;    // = MarshallLaw::NHIST (checked in the .cpp)

  FixMarshallHistory(class LAMMPS *, int, char **);
  ~FixMarshallHistory() override;
  int setmask() override;
  void init() override;
  void setup_post_neighbor() override;
  void pre_exchange() override;
  void min_pre_exchange() override { pre_exchange(); }
  void post_neighbor() override;
  void min_post_neighbor() override { post_neighbor(); }
  void post_run() override { pre_exchange(); }

  void grow_arrays(int) override;
  void copy_arrays(int, int, int) override;
  void set_arrays(int) override;
  int pack_exchange(int, double *) override;
  int unpack_exchange(int, double *) override;
  int pack_restart(int, double *) override;
  void unpack_restart(int, int) override;
  int size_restart(int) override;
  int maxsize_restart() override;
  int pack_reverse_comm_size(int, int) override;
  int pack_reverse_comm(int, int, double *) override;
  void unpack_reverse_comm(int, int *, double *) override;
  double memory_usage() override;

  class Pair *pair;    // the pair style whose list this fix follows

  // beside the neighbor list (valid from post_neighbor on): flag 1 = a contact
  int **firstflag;
  double **firstvalue;

 private:
  // per-neighbour buffers, in list order
  int *flags;
  double *values;
  long maxneigh;     // entries allocated in flags (values: NHIST times as many)
  int maxatom;       // size of firstflag/firstvalue
  int maxatom_peratom;    // size of the per-atom arrays
  int built;         // 1 once post_neighbor has aligned histories with a list
  int nlocal_neigh, nall_neigh;    // atom counts when the list was built

  // per-atom partner lists (valid from pre_exchange / unpack_* to post_neighbor)
  int *npartner;
  tagint **partner;
  double **valuepartner;
  MarshallArena<tagint> tagarena;
  MarshallArena<double> valarena;
  int maxpartner;
  int commflag;    // what reverse communication carries: counts or partner lists

  void take(int i, int n);    // per-atom storage for n partners of atom i
};

}    // namespace LAMMPS_NS

#endif
#endif
