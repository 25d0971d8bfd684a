/* Internal fix of pair_style marshall: contact histories beside the neighbor list, moved
   through per-atom partner lists at re-neighboring (see the header). */

#include "fix_marshall_history.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "marshall_law.h"
#include "memory.h"
#include "neigh_list.h"
#include "pair.h"

#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;
using MarshallLaw::NHIST;
static_assert(FixMarshallHistory::NHIST_ == NHIST, "history size");

enum { COUNTS, PARTNERS };    // what the reverse communication carries

template <typename T> T *MarshallArena<T>::get(int n)
{
  while (cur < blocks.size() && caps[cur] - used < n) {
    cur++;
    used = 0;
  }
  if (cur == blocks.size()) {
    const int cap = n > BLOCK ? n : BLOCK;
    blocks.emplace_back(new T[cap]);
    caps.push_back(cap);
    used = 0;
  }
  T *p = blocks[cur].get() + used;
  used += n;
  return p;
}

template <typename T> double MarshallArena<T>::bytes() const
{
  double b = 0.0;
  for (int c : caps) b += (double) c * sizeof(T);
  return b;
}

FixMarshallHistory::FixMarshallHistory(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), pair(nullptr), firstflag(nullptr), firstvalue(nullptr), flags(nullptr),
    values(nullptr), maxneigh(0), maxatom(0), maxatom_peratom(0), built(0), nlocal_neigh(0), nall_neigh(0),
    npartner(nullptr), partner(nullptr), valuepartner(nullptr), maxpartner(0), commflag(COUNTS)
{
  if (narg != 3) error->all(FLERR, "Illegal fix MARSHALL/HISTORY command: it takes no arguments");
  restart_peratom = 1;
  create_attribute = 1;
  maxexchange_dynamic = 1;
  maxexchange = 1;
  comm_reverse = 1;    // the counts; the partner lists go by reverse_comm_variable

  grow_arrays(atom->nmax);
  atom->add_callback(Atom::GROW);
  atom->add_callback(Atom::RESTART);
}

FixMarshallHistory::~FixMarshallHistory()
{
  atom->delete_callback(id, Atom::GROW);
  atom->delete_callback(id, Atom::RESTART);
  memory->destroy(npartner);
  memory->sfree(partner);
  memory->sfree(valuepartner);
  memory->sfree(firstflag);
  memory->sfree(firstvalue);
  memory->destroy(flags);
  memory->destroy(values);
}

int FixMarshallHistory::setmask()
{
  return PRE_EXCHANGE | MIN_PRE_EXCHANGE | POST_NEIGHBOR | MIN_POST_NEIGHBOR | POST_RUN;
}

void FixMarshallHistory::init()
{
  if (!atom->tag_enable) error->all(FLERR, "pair marshall: contact histories need atom IDs");
  if (!pair) error->all(FLERR, "fix MARSHALL/HISTORY is internal to pair_style marshall");
}

void FixMarshallHistory::setup_post_neighbor()
{
  post_neighbor();
}

void FixMarshallHistory::take(int i, int n)
{
  partner[i] = tagarena.get(n);
  valuepartner[i] = valarena.get(n * NHIST);
}

/* Copy every contact beside the list into the partner lists of both of its atoms (ghost
   partners go to their owners with newton_pair on).  Called at each re-neighboring before
   atoms move between ranks, and at the end of each run so that restart files, atom
   sorting and deletion between runs see current values. */
void FixMarshallHistory::pre_exchange()
{
  if (!built || !pair || !pair->list) return;    // no list yet: the per-atom lists are current
  const int newton = force->newton_pair;
  const tagint *tag = atom->tag;
  NeighList *list = pair->list;
  const int inum = list->inum;
  const int *ilist = list->ilist, *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;
  const int ncount = newton ? nall_neigh : nlocal_neigh;

  tagarena.reset();
  valarena.reset();
  for (int i = 0; i < ncount; i++) npartner[i] = 0;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int *fl = firstflag[i];
    for (int jj = 0; jj < numneigh[i]; jj++)
      if (fl[jj]) {
        npartner[i]++;
        const int j = firstneigh[i][jj] & NEIGHMASK;
        if (j < ncount) npartner[j]++;
      }
  }
  if (newton) {
    commflag = COUNTS;
    comm->reverse_comm(this, 1);
  }
  for (int i = 0; i < ncount; i++) take(i, npartner[i]);
  for (int i = 0; i < ncount; i++) npartner[i] = 0;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int *fl = firstflag[i];
    const double *val = firstvalue[i];
    for (int jj = 0; jj < numneigh[i]; jj++) {
      if (!fl[jj]) continue;
      const int j = firstneigh[i][jj] & NEIGHMASK;
      const double *h = val + (long) jj * NHIST;
      int m = npartner[i]++;
      partner[i][m] = tag[j];
      memcpy(valuepartner[i] + m * NHIST, h, sizeof(double) * NHIST);
      if (j < ncount) {    // identity transfer: the values are the lower-ID atom's either way
        m = npartner[j]++;
        partner[j][m] = tag[i];
        memcpy(valuepartner[j] + m * NHIST, h, sizeof(double) * NHIST);
      }
    }
  }
  if (newton) {
    commflag = PARTNERS;
    comm->reverse_comm_variable(this);
  }

  maxpartner = 0;
  for (int i = 0; i < nlocal_neigh; i++) maxpartner = MAX(maxpartner, npartner[i]);
  maxexchange = (NHIST + 1) * maxpartner + 1;
  for (int i = nlocal_neigh; i < atom->nlocal; i++) npartner[i] = 0;
  // the values beside the list stay the current ones: after `run ... pre no` the next run
  // goes on with this list and updates them, and the next pre_exchange copies them again
}

/* Put each owned atom's partner values beside the new list's pairs: the pair (i,j) is a
   contact if j's ID is among i's partners.  The REQ_HISTORY bit of the list (overlap at
   build) is cleared; adhesive contacts also live in tension, so every pair is looked up. */
void FixMarshallHistory::post_neighbor()
{
  if (!pair || !pair->list) return;
  NeighList *list = pair->list;
  const tagint *tag = atom->tag;
  const int inum = list->inum;
  const int *ilist = list->ilist, *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;

  if (atom->nmax > maxatom) {
    maxatom = atom->nmax;
    firstflag = (int **) memory->srealloc(firstflag, sizeof(int *) * maxatom, "marshall/history:firstflag");
    firstvalue = (double **) memory->srealloc(firstvalue, sizeof(double *) * maxatom,
                                              "marshall/history:firstvalue");
  }
  long total = 0;
  for (int ii = 0; ii < inum; ii++) total += numneigh[ilist[ii]];
  if (total > maxneigh) {
    maxneigh = total + total / 4 + 64;
    memory->destroy(flags);
    memory->destroy(values);
    memory->create(flags, maxneigh, "marshall/history:flags");
    memory->create(values, maxneigh * NHIST, "marshall/history:values");
  }

  long off = 0;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    int *jlist = firstneigh[i];
    const int jnum = numneigh[i];
    int *fl = flags + off;
    double *val = values + off * NHIST;
    firstflag[i] = fl;
    firstvalue[i] = val;
    const int np = npartner[i];
    const tagint *pi = partner[i];
    for (int jj = 0; jj < jnum; jj++) {
      jlist[jj] &= ~(1 << HISTBITS);
      const tagint jtag = tag[jlist[jj] & NEIGHMASK];
      int m = 0;
      while (m < np && pi[m] != jtag) m++;
      fl[jj] = m < np;
      if (m < np) memcpy(val + (long) jj * NHIST, valuepartner[i] + m * NHIST, sizeof(double) * NHIST);
    }
    off += jnum;
  }
  nlocal_neigh = atom->nlocal;
  nall_neigh = atom->nlocal + atom->nghost;
  built = 1;
}

void FixMarshallHistory::grow_arrays(int nmax)
{
  const int old = maxatom_peratom;
  memory->grow(npartner, nmax, "marshall/history:npartner");
  partner = (tagint **) memory->srealloc(partner, sizeof(tagint *) * nmax, "marshall/history:partner");
  valuepartner =
      (double **) memory->srealloc(valuepartner, sizeof(double *) * nmax, "marshall/history:valuepartner");
  for (int i = old; i < nmax; i++) npartner[i] = 0;
  maxatom_peratom = nmax;
}

void FixMarshallHistory::copy_arrays(int i, int j, int /*delflag*/)
{
  npartner[j] = npartner[i];
  partner[j] = partner[i];
  valuepartner[j] = valuepartner[i];
}

void FixMarshallHistory::set_arrays(int i)
{
  npartner[i] = 0;
}

int FixMarshallHistory::pack_exchange(int i, double *buf)
{
  int m = 0;
  buf[m++] = npartner[i];
  for (int k = 0; k < npartner[i]; k++) {
    buf[m++] = ubuf(partner[i][k]).d;
    memcpy(buf + m, valuepartner[i] + k * NHIST, sizeof(double) * NHIST);
    m += NHIST;
  }
  return m;
}

int FixMarshallHistory::unpack_exchange(int nlocal, double *buf)
{
  int m = 0;
  const int n = static_cast<int>(buf[m++]);
  npartner[nlocal] = n;
  take(nlocal, n);
  for (int k = 0; k < n; k++) {
    partner[nlocal][k] = (tagint) ubuf(buf[m++]).i;
    memcpy(valuepartner[nlocal] + k * NHIST, buf + m, sizeof(double) * NHIST);
    m += NHIST;
  }
  return m;
}

int FixMarshallHistory::pack_restart(int i, double *buf)
{
  int m = 1;    // buf[0] = number of values, LAMMPS's convention
  buf[m++] = MarshallLaw::HISTORY_FORMAT;
  buf[m++] = npartner[i];
  for (int k = 0; k < npartner[i]; k++) {
    buf[m++] = ubuf(partner[i][k]).d;
    memcpy(buf + m, valuepartner[i] + k * NHIST, sizeof(double) * NHIST);
    m += NHIST;
  }
  buf[0] = m;
  return m;
}

void FixMarshallHistory::unpack_restart(int nlocal, int nth)
{
  double **extra = atom->extra;
  int m = 0;
  for (int i = 0; i < nth; i++) m += static_cast<int>(extra[nlocal][m]);
  m++;
  if (extra[nlocal][m++] != MarshallLaw::HISTORY_FORMAT)
    error->one(FLERR, "pair marshall: the restart file holds contact histories of another build of "
               "the plugin (another layout); read it with that build, or start the run anew");
  const int n = static_cast<int>(extra[nlocal][m++]);
  npartner[nlocal] = n;
  take(nlocal, n);
  for (int k = 0; k < n; k++) {
    partner[nlocal][k] = (tagint) ubuf(extra[nlocal][m++]).i;
    memcpy(valuepartner[nlocal] + k * NHIST, &extra[nlocal][m], sizeof(double) * NHIST);
    m += NHIST;
  }
}

int FixMarshallHistory::size_restart(int i)
{
  return 3 + npartner[i] * (1 + NHIST);
}

int FixMarshallHistory::maxsize_restart()
{
  int mine = 0, all = 0;
  for (int i = 0; i < atom->nlocal; i++) mine = MAX(mine, npartner[i]);
  MPI_Allreduce(&mine, &all, 1, MPI_INT, MPI_MAX, world);
  return 3 + all * (1 + NHIST);
}

int FixMarshallHistory::pack_reverse_comm_size(int n, int first)
{
  int m = 0;
  for (int i = first; i < first + n; i++) m += 1 + npartner[i] * (1 + NHIST);
  return m;
}

int FixMarshallHistory::pack_reverse_comm(int n, int first, double *buf)
{
  int m = 0;
  for (int i = first; i < first + n; i++) {
    buf[m++] = npartner[i];
    if (commflag != PARTNERS) continue;
    for (int k = 0; k < npartner[i]; k++) {
      buf[m++] = ubuf(partner[i][k]).d;
      memcpy(buf + m, valuepartner[i] + k * NHIST, sizeof(double) * NHIST);
      m += NHIST;
    }
  }
  return m;
}

void FixMarshallHistory::unpack_reverse_comm(int n, int *list, double *buf)
{
  int m = 0;
  for (int q = 0; q < n; q++) {
    const int j = list[q];
    const int nk = static_cast<int>(buf[m++]);
    if (commflag != PARTNERS) {
      npartner[j] += nk;
      continue;
    }
    for (int k = 0; k < nk; k++) {
      const int slot = npartner[j]++;
      partner[j][slot] = (tagint) ubuf(buf[m++]).i;
      memcpy(valuepartner[j] + slot * NHIST, buf + m, sizeof(double) * NHIST);
      m += NHIST;
    }
  }
}

double FixMarshallHistory::memory_usage()
{
  double bytes = (double) maxatom_peratom * (sizeof(int) + sizeof(tagint *) + sizeof(double *));
  bytes += (double) maxatom * (sizeof(int *) + sizeof(double *));
  bytes += (double) maxneigh * (sizeof(int) + NHIST * sizeof(double));
  bytes += tagarena.bytes() + valarena.bytes();
  return bytes;
}
