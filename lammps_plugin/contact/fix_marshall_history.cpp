/* Internal fix of pair_style marshall: per-atom contact histories (see the header). */

#include "fix_marshall_history.h"

#include "atom.h"
#include "error.h"
#include "marshall_law.h"
#include "memory.h"

#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;
using MarshallLaw::NHIST;
static_assert(FixMarshallHistory::NHIST_ == NHIST, "history size");

FixMarshallHistory::FixMarshallHistory(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), npartner(nullptr), partner(nullptr), stamp(nullptr), values(nullptr)
{
  if (narg != 3) error->all(FLERR, "Illegal fix MARSHALL/HISTORY command: it takes no arguments");
  restart_peratom = 1;
  create_attribute = 1;
  maxexchange = 1 + MAXPARTNER * (1 + NHIST);

  grow_arrays(atom->nmax);
  atom->add_callback(Atom::GROW);
  atom->add_callback(Atom::RESTART);
  for (int i = 0; i < atom->nmax; i++) npartner[i] = 0;
}

FixMarshallHistory::~FixMarshallHistory()
{
  atom->delete_callback(id, Atom::GROW);
  atom->delete_callback(id, Atom::RESTART);
  memory->destroy(npartner);
  memory->destroy(partner);
  memory->destroy(stamp);
  memory->destroy(values);
}

int FixMarshallHistory::setmask()
{
  return 0;
}

void FixMarshallHistory::grow_arrays(int nmax)
{
  memory->grow(npartner, nmax, "marshall/history:npartner");
  memory->grow(partner, nmax, MAXPARTNER, "marshall/history:partner");
  memory->grow(stamp, nmax, MAXPARTNER, "marshall/history:stamp");
  memory->grow(values, nmax, MAXPARTNER * NHIST, "marshall/history:values");
}

void FixMarshallHistory::copy_arrays(int i, int j, int /*delflag*/)
{
  npartner[j] = npartner[i];
  for (int k = 0; k < npartner[i]; k++) {
    partner[j][k] = partner[i][k];
    stamp[j][k] = stamp[i][k];
  }
  memcpy(values[j], values[i], sizeof(double) * npartner[i] * NHIST);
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
    for (int v = 0; v < NHIST; v++) buf[m++] = values[i][k * NHIST + v];
  }
  return m;
}

int FixMarshallHistory::unpack_exchange(int nlocal, double *buf)
{
  int m = 0;
  npartner[nlocal] = static_cast<int>(buf[m++]);
  for (int k = 0; k < npartner[nlocal]; k++) {
    partner[nlocal][k] = (tagint) ubuf(buf[m++]).i;
    stamp[nlocal][k] = -1;
    for (int v = 0; v < NHIST; v++) values[nlocal][k * NHIST + v] = buf[m++];
  }
  return m;
}

int FixMarshallHistory::pack_restart(int i, double *buf)
{
  int m = 1;    // buf[0] = number of values, LAMMPS's convention
  buf[m++] = npartner[i];
  for (int k = 0; k < npartner[i]; k++) {
    buf[m++] = ubuf(partner[i][k]).d;
    for (int v = 0; v < NHIST; v++) buf[m++] = values[i][k * NHIST + v];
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
  npartner[nlocal] = static_cast<int>(extra[nlocal][m++]);
  if (npartner[nlocal] > MAXPARTNER)
    error->one(FLERR, "fix MARSHALL/HISTORY: restart file holds {} contacts on one atom, more than {}",
               npartner[nlocal], MAXPARTNER);
  for (int k = 0; k < npartner[nlocal]; k++) {
    partner[nlocal][k] = (tagint) ubuf(extra[nlocal][m++]).i;
    stamp[nlocal][k] = -1;
    for (int v = 0; v < NHIST; v++) values[nlocal][k * NHIST + v] = extra[nlocal][m++];
  }
}

int FixMarshallHistory::size_restart(int i)
{
  return 2 + npartner[i] * (1 + NHIST);
}

int FixMarshallHistory::maxsize_restart()
{
  return 2 + MAXPARTNER * (1 + NHIST);
}

double FixMarshallHistory::memory_usage()
{
  return (double) atom->nmax * (sizeof(int) + MAXPARTNER * (sizeof(tagint) + sizeof(int) + NHIST * sizeof(double)));
}

int FixMarshallHistory::create(int i, tagint p, int s)
{
  const int k = npartner[i];
  if (k >= MAXPARTNER)
    error->one(FLERR, "pair marshall: atom {} has more than {} contacts", atom->tag[i], MAXPARTNER);
  partner[i][k] = p;
  stamp[i][k] = s;
  npartner[i] = k + 1;
  double *h = values[i] + k * NHIST;
  for (int v = 0; v < NHIST; v++) h[v] = 0.0;
  return k;
}

void FixMarshallHistory::purge(int nlocal, int s)
{
  for (int i = 0; i < nlocal; i++) {
    int kept = 0;
    for (int k = 0; k < npartner[i]; k++) {
      if (stamp[i][k] != s) continue;
      if (kept != k) {
        partner[i][kept] = partner[i][k];
        stamp[i][kept] = stamp[i][k];
        memcpy(values[i] + kept * NHIST, values[i] + k * NHIST, sizeof(double) * NHIST);
      }
      kept++;
    }
    npartner[i] = kept;
  }
}
