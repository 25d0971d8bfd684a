/* fix wall/marshall: flat wall with the Marshall-Li contact model (see the header). */

#include "fix_wall_marshall.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "pair_marshall.h"
#include "update.h"

#include <cmath>
#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;
using namespace MarshallLaw;

/* fix ID group wall/marshall zplane z0 [E v] [nu v] [gamma v] [e v] [mu v] [theta_crit v]
   [eta_t v] [eta_r v]; material keywords default to the particle's (pair_coeff I I). */
FixWallMarshall::FixWallMarshall(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), mat(nullptr), incontact(nullptr), whist(nullptr)
{
  if (narg < 5 || strcmp(arg[3], "zplane") != 0)
    error->all(FLERR, "fix wall/marshall: expected 'fix ID group wall/marshall zplane z0 [keyword value ...]'");
  z0 = utils::numeric(FLERR, arg[4], false, lmp);
  for (int q = 0; q < PairMarshall::NPARAM; q++) wgiven[q] = 0;
  PairMarshall::parse_material(lmp, "fix wall/marshall", narg - 5, arg + 5, wparam, wgiven);
  if (!atom->radius_flag || !atom->rmass_flag || !atom->omega_flag || !atom->torque_flag) error->all(FLERR, "fix wall/marshall requires atom_style sphere");

  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 2;
  global_freq = 1;
  extscalar = 0;
  extvector = 0;
  restart_peratom = 1;
  create_attribute = 1;
  maxexchange = 1 + NHIST;
  ncontact_now = 0;
  fz_now = 0.0;
  reduced = 0;
  total[0] = total[1] = 0.0;

  grow_arrays(atom->nmax);
  atom->add_callback(Atom::GROW);
  atom->add_callback(Atom::RESTART);
  for (int i = 0; i < atom->nmax; i++) incontact[i] = 0;
}

FixWallMarshall::~FixWallMarshall()
{
  atom->delete_callback(id, Atom::GROW);
  atom->delete_callback(id, Atom::RESTART);
  memory->destroy(incontact);
  memory->destroy(whist);
  delete[] mat;
}

int FixWallMarshall::setmask()
{
  return POST_FORCE;
}

void FixWallMarshall::init()
{
  if (domain->zperiodic)
    error->all(FLERR, "fix wall/marshall: the box is periodic in z; a wall at z = {} needs "
               "boundary ... f or s in z", z0);
  // pair_style marshall itself or as a sub-style of pair hybrid(/overlay); pair_match
  // returns it by its style name, so the cast is safe
  auto pair = static_cast<PairMarshall *>(force->pair_match("marshall", 0));
  if (!pair)
    error->all(FLERR, "fix wall/marshall needs pair_style marshall, alone or once in pair hybrid "
               "(the particle's material comes from its pair_coeff I I)");
  const int n = atom->ntypes;
  delete[] mat;
  mat = new Material[n + 1];
  for (int t = 1; t <= n; t++) {
    if (!pair->type_is_set(t))
      error->all(FLERR, "fix wall/marshall: type {} has no pair_coeff {} {} for pair marshall", t, t, t);
    double w[8];
    const double *pt = pair->type_params(t);
    for (int q = 0; q < 8; q++) w[q] = wgiven[q] ? wparam[q] : pt[q];
    mat[t] = pair->wall_material(t, w);
  }
}

void FixWallMarshall::setup(int vflag)
{
  post_force(vflag);
}

void FixWallMarshall::post_force(int /*vflag*/)
{
  FlushDenormals guard;    // denormals are zero in here, and only in here (marshall_law.h)
  const bool update_history = !update->setupflag;
  const double dt = update->dt;
  double **x = atom->x, **v = atom->v, **f = atom->f;
  double **omega = atom->omega, **torque = atom->torque;
  const double *radius = atom->radius, *rmass = atom->rmass;
  const int *type = atom->type, *mask = atom->mask;
  const int nlocal = atom->nlocal;
  static const double nvec[3] = {0.0, 0.0, 1.0};    // from the wall to the particle
  ncontact_now = 0;
  fz_now = 0.0;
  reduced = 0;

  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double gap = x[i][2] - z0;
    const double delta = radius[i] - gap;
    double *h = whist[i];
    if (!incontact[i]) {
      if (delta < 0.0) continue;    // creation at first geometric touch
      for (int q = 0; q < NHIST; q++) h[q] = 0.0;
      init_history(mat[type[i]], radius[i], rmass[i], h);
    }
    double fa[3], ta[3], tb[3];
    // wall limit: R = r_i, M = m_i, the wall at rest and not rotating
    if (!contact(mat[type[i]], nvec, delta, v[i], radius[i] - delta, 0.0, omega[i], nullptr, dt,
                 update_history, h, fa, ta, tb)) {
      incontact[i] = 0;
      continue;
    }
    incontact[i] = 1;
    ncontact_now++;
    fz_now += fa[2];
    for (int k = 0; k < 3; k++) {
      f[i][k] += fa[k];
      torque[i][k] += ta[k];
    }
  }
}

/* sums over all ranks, once per force evaluation (thermo asks every rank alike) */
void FixWallMarshall::reduce()
{
  if (reduced) return;
  const double mine[2] = {(double) ncontact_now, fz_now};
  MPI_Allreduce(mine, total, 2, MPI_DOUBLE, MPI_SUM, world);
  reduced = 1;
}

double FixWallMarshall::compute_scalar()
{
  reduce();
  return total[0];
}

double FixWallMarshall::compute_vector(int n)
{
  reduce();
  return total[n];
}

void FixWallMarshall::grow_arrays(int nmax)
{
  memory->grow(incontact, nmax, "wall/marshall:incontact");
  memory->grow(whist, nmax, NHIST, "wall/marshall:history");
}

void FixWallMarshall::copy_arrays(int i, int j, int /*delflag*/)
{
  incontact[j] = incontact[i];
  memcpy(whist[j], whist[i], sizeof(double) * NHIST);
}

void FixWallMarshall::set_arrays(int i)
{
  incontact[i] = 0;
}

int FixWallMarshall::pack_exchange(int i, double *buf)
{
  buf[0] = incontact[i];
  for (int q = 0; q < NHIST; q++) buf[1 + q] = whist[i][q];
  return 1 + NHIST;
}

int FixWallMarshall::unpack_exchange(int nlocal, double *buf)
{
  incontact[nlocal] = static_cast<int>(buf[0]);
  for (int q = 0; q < NHIST; q++) whist[nlocal][q] = buf[1 + q];
  return 1 + NHIST;
}

int FixWallMarshall::pack_restart(int i, double *buf)
{
  buf[0] = 3 + NHIST;
  buf[1] = HISTORY_FORMAT;
  buf[2] = incontact[i];
  for (int q = 0; q < NHIST; q++) buf[3 + q] = whist[i][q];
  return 3 + NHIST;
}

void FixWallMarshall::unpack_restart(int nlocal, int nth)
{
  double **extra = atom->extra;
  int m = 0;
  for (int i = 0; i < nth; i++) m += static_cast<int>(extra[nlocal][m]);
  m++;
  if (extra[nlocal][m++] != HISTORY_FORMAT)
    error->one(FLERR, "fix wall/marshall: the restart file holds wall contacts of another build of "
               "the plugin (another layout); read it with that build, or start the run anew");
  incontact[nlocal] = static_cast<int>(extra[nlocal][m++]);
  for (int q = 0; q < NHIST; q++) whist[nlocal][q] = extra[nlocal][m++];
}

int FixWallMarshall::size_restart(int /*i*/)
{
  return 3 + NHIST;
}

int FixWallMarshall::maxsize_restart()
{
  return 3 + NHIST;
}

double FixWallMarshall::memory_usage()
{
  return (double) atom->nmax * (sizeof(int) + NHIST * sizeof(double));
}
