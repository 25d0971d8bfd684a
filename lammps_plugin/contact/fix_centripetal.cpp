/* fix centripetal: F_i = -m_i a (r_i - c)/|r_i - c| (see the header). */

#include "fix_centripetal.h"

#include "atom.h"
#include "error.h"
#include "update.h"

#include <cmath>

// no fused multiply-adds in this file (g++ fuses by default in C++ even with -std=c++17): the
// forces are then those of LAMMPS's addforce to the last bit
#pragma GCC optimize("fp-contract=off")

using namespace LAMMPS_NS;
using namespace FixConst;

/* fix ID group centripetal a x0 y0 z0: a [m/s^2] >= 0 toward the point (x0, y0, z0) [m] */
FixCentripetal::FixCentripetal(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), accel(0.0), energy_now(0.0), reduced(0), energy_all(0.0)
{
  if (narg != 7)
    error->all(FLERR, "fix centripetal: expected 'fix ID group centripetal a x0 y0 z0' "
               "(a = acceleration toward the point (x0, y0, z0) [m/s^2, m]), got {} arguments "
               "after the style", narg - 3);
  accel = utils::numeric(FLERR, arg[3], false, lmp);
  // utils::numeric refuses non-numbers, inf and nan with its own one-line error
  if (accel < 0.0)
    error->all(FLERR, "fix centripetal: a = {} is not allowed; allowed: an acceleration >= 0 "
               "[m/s^2] (toward the centre)", arg[3]);
  for (int k = 0; k < 3; k++) centre[k] = utils::numeric(FLERR, arg[4 + k], false, lmp);
  scalar_flag = 1;
  global_freq = 1;
  extscalar = 1;
}

int FixCentripetal::setmask()
{
  return POST_FORCE;
}

void FixCentripetal::setup(int vflag)
{
  post_force(vflag);
}

/* Each atom of the group is pulled toward the centre with the force of a constant acceleration:
   F_i = -m_i a (r_i - c)/|r_i - c| [N]; none at the centre itself.  The arithmetic is that of
   `fix addforce v_fx v_fy v_fz` with v_fx = -a*mass*dx/v_r (left to right), so the two agree
   to the last bit.  The potential energy is m_i a |r_i - c| [J]. */
void FixCentripetal::post_force(int /*vflag*/)
{
  double **x = atom->x, **f = atom->f;
  const double *rmass = atom->rmass, *mass = atom->mass;
  const int *type = atom->type, *mask = atom->mask;
  const int nlocal = atom->nlocal;
  const double minus_a = -accel;
  double e = 0.0;
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double dx = x[i][0] - centre[0], dy = x[i][1] - centre[1], dz = x[i][2] - centre[2];
    const double r = std::sqrt(dx * dx + dy * dy + dz * dz);
    if (r == 0.0) continue;
    const double m = rmass ? rmass[i] : mass[type[i]];
    const double ma = minus_a * m;
    f[i][0] += ma * dx / r;
    f[i][1] += ma * dy / r;
    f[i][2] += ma * dz / r;
    e += m * accel * r;
  }
  energy_now = e;
  reduced = 0;
}

double FixCentripetal::compute_scalar()
{
  if (!reduced) {
    MPI_Allreduce(&energy_now, &energy_all, 1, MPI_DOUBLE, MPI_SUM, world);
    reduced = 1;
  }
  return energy_all;
}
