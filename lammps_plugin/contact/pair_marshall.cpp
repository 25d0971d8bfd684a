/* pair_style marshall: Marshall-Li adhesive contacts (Ruan & Li 2022, App. A).
   See pair_marshall.h and docs/pair_marshall.md. */

#include "pair_marshall.h"
#include "marshall_lanes.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "fix_marshall_history.h"
#include "force.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "update.h"

#include <cmath>
#include <cstring>
#include <string>

using namespace LAMMPS_NS;
using namespace MarshallLaw;

static const char *HISTORY_ID = "PAIR_MARSHALL_HISTORY";
static const char *DUMMY_ID = "PAIR_MARSHALL_HISTORY_DUMMY";
static const char *PARAM_NAMES[] = {"E", "nu", "gamma", "e", "mu", "theta_crit", "eta_t", "eta_r"};

PairMarshall::PairMarshall(LAMMPS *lmp) : Pair(lmp)
{
  single_enable = 1;
  no_virial_fdotr_compute = 1;
  centroidstressflag = CENTROID_NOTAVAIL;
  finitecutflag = 1;
  restartinfo = 1;    // the coefficients go into restart files; the histories too (their fix)
  beyond_contact = 1;    // contacts live on in tension, out to -delta_C
  nondefault_history_transfer = 1;    // canonical orientation: both atoms hold the same values
  single_extra = 12;
  svector = new double[single_extra];
  param = nullptr;
  typeset = nullptr;
  mat = nullptr;
  pp_param = nullptr;
  maxrad = nullptr;
  hist = nullptr;
  lanes = new Lanes;
  if (modify->get_fix_by_id(DUMMY_ID) || modify->get_fix_by_id(HISTORY_ID))
    error->all(FLERR, "pair marshall: one instance only (also inside pair hybrid)");
  // placeholder, replaced by the history fix in init_style(): the history fix then sits at
  // this place in the list of fixes (before the integrator's), and finds the per-atom
  // histories of a restart file, which are read after the pair style
  modify->add_fix(std::string(DUMMY_ID) + " all DUMMY");
}

PairMarshall::~PairMarshall()
{
  delete[] svector;
  delete lanes;
  if (modify) {
    if (modify->get_fix_by_id(HISTORY_ID)) modify->delete_fix(HISTORY_ID);
    if (modify->get_fix_by_id(DUMMY_ID)) modify->delete_fix(DUMMY_ID);
  }
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
    memory->destroy(dcmax);
    memory->destroy(param);
    memory->destroy(pp_param);
    delete[] typeset;
    delete[] maxrad;
    for (int i = 0; i <= atom->ntypes; i++) delete[] mat[i];
    delete[] mat;
  }
}

void PairMarshall::allocate()
{
  allocated = 1;
  const int n = atom->ntypes;
  memory->create(setflag, n + 1, n + 1, "pair:setflag");
  memory->create(cutsq, n + 1, n + 1, "pair:cutsq");
  memory->create(dcmax, n + 1, n + 1, "pair:dcmax");
  memory->create(param, n + 1, NPARAM, "pair:param");
  memory->create(pp_param, (n + 1) * (n + 1), NPARAM, "pair:pp_param");
  typeset = new int[n + 1];
  maxrad = new double[n + 1];
  mat = new Material *[n + 1];
  for (int i = 0; i <= n; i++) {
    mat[i] = new Material[n + 1];
    typeset[i] = 0;
    maxrad[i] = 0.0;
    for (int j = 0; j <= n; j++) setflag[i][j] = 0;
  }
}

void PairMarshall::settings(int narg, char ** /*arg*/)
{
  if (narg != 0) error->all(FLERR, "pair_style marshall takes no arguments; material goes into pair_coeff");
}

/* pair_coeff I J E value nu value gamma value e value mu value theta_crit value
              [eta_t value] [eta_r value]                                         */
void PairMarshall::coeff(int narg, char **arg)
{
  if (narg < 2) error->all(FLERR, "pair_coeff for marshall: need I J and keyword/value pairs");
  if (!allocated) allocate();
  int ilo, ihi, jlo, jhi;
  utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
  utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);

  double p[NPARAM];
  int given[NPARAM] = {0};
  p[P_ETA_T] = p[P_ETA_R] = 1.0;
  given[P_ETA_T] = given[P_ETA_R] = 1;
  parse_material(lmp, "pair_coeff marshall", narg - 2, arg + 2, p, given);
  for (int q = 0; q < NPARAM; q++)
    if (!given[q]) error->all(FLERR, "pair_coeff marshall: keyword {} is missing", PARAM_NAMES[q]);

  const int n = atom->ntypes;
  int count = 0;
  for (int i = ilo; i <= ihi; i++)
    for (int j = MAX(jlo, i); j <= jhi; j++) {
      if (i == j) {
        for (int q = 0; q < NPARAM; q++) param[i][q] = p[q];
        typeset[i] = 1;
      }
      for (int q = 0; q < NPARAM; q++) pp_param[i * (n + 1) + j][q] = p[q];
      setflag[i][j] = 1;
      count++;
    }
  if (count == 0) error->all(FLERR, "pair_coeff marshall: no type pair in {} {}", arg[0], arg[1]);
}

/* keyword/value pairs of the material (pair_coeff, fix wall/marshall) into p[NPARAM]; each
   value checked against its allowed range, an error naming the keyword otherwise */
void PairMarshall::parse_material(LAMMPS *lmp, const char *who, int narg, char **arg, double *p, int *given)
{
  struct Range {
    double lo, hi;
    bool lo_open, hi_open;
    const char *text;
  };
  static const Range RANGES[NPARAM] = {
      {0.0, INFINITY, true, true, "> 0 Pa"},         {-1.0, 0.5, true, true, "in (-1, 0.5)"},
      {0.0, INFINITY, false, true, ">= 0 J/m^2"},    {0.0, 1.0, true, false, "in (0, 1]"},
      {0.0, INFINITY, false, true, ">= 0"},          {0.0, INFINITY, false, true, ">= 0 rad"},
      {0.0, INFINITY, false, true, ">= 0"},          {0.0, INFINITY, false, true, ">= 0"}};
  Error *error = lmp->error;
  for (int iarg = 0; iarg < narg; iarg += 2) {
    int k = -1;
    for (int q = 0; q < NPARAM; q++)
      if (strcmp(arg[iarg], PARAM_NAMES[q]) == 0) k = q;
    if (k < 0)
      error->all(FLERR, "{}: unknown keyword '{}'; allowed: E nu gamma e mu theta_crit eta_t eta_r", who,
                 arg[iarg]);
    if (iarg + 1 >= narg) error->all(FLERR, "{}: keyword {} needs a value", who, arg[iarg]);
    const double x = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
    const Range &r = RANGES[k];
    const bool ok = (r.lo_open ? x > r.lo : x >= r.lo) && (r.hi_open ? x < r.hi : x <= r.hi);
    if (!ok) error->all(FLERR, "{}: {} = {} must be {}", who, PARAM_NAMES[k], x, r.text);
    p[k] = x;
    given[k] = 1;
  }
}

/* Effective material of two bodies (Eq. A2 and Marshall 2009):
   E* = [(1-nu_i^2)/E_i + (1-nu_j^2)/E_j]^-1, G* = [(2-nu_i)/G_i + (2-nu_j)/G_j]^-1,
   gamma = sqrt(gamma_i gamma_j) (work of adhesion 2 sqrt(gamma_i gamma_j)),
   e, mu, theta_crit: geometric means, eta ratios: arithmetic means. */
Material PairMarshall::mix(const double *pi, const double *pj) const
{
  Material m;
  m.Estar = 1.0 / ((1.0 - pi[P_NU] * pi[P_NU]) / pi[P_E] + (1.0 - pj[P_NU] * pj[P_NU]) / pj[P_E]);
  const double Gi = pi[P_E] / (2.0 * (1.0 + pi[P_NU])), Gj = pj[P_E] / (2.0 * (1.0 + pj[P_NU]));
  m.Gstar = 1.0 / ((2.0 - pi[P_NU]) / Gi + (2.0 - pj[P_NU]) / Gj);
  m.gamma = std::sqrt(pi[P_GAMMA] * pj[P_GAMMA]);
  m.alpha = alpha_from_restitution(std::sqrt(pi[P_E_REST] * pj[P_E_REST]));
  m.mu = std::sqrt(pi[P_MU] * pj[P_MU]);
  m.theta_crit = std::sqrt(pi[P_THETA] * pj[P_THETA]);
  m.ratio_t = 0.5 * (pi[P_ETA_T] + pj[P_ETA_T]);
  m.ratio_r = 0.5 * (pi[P_ETA_R] + pj[P_ETA_R]);
  return m;
}

Material PairMarshall::wall_material(int itype, const double *wall) const
{
  return mix(param[itype], wall);
}

void PairMarshall::init_style()
{
  if (!atom->radius_flag || !atom->rmass_flag || !atom->omega_flag || !atom->torque_flag)
    error->all(FLERR, "pair marshall requires atom_style sphere (radius, rmass, omega, torque)");
  if (!comm->ghost_velocity)
    error->all(FLERR, "pair marshall requires comm_modify vel yes (ghost atoms carry velocity "
               "and spin)");

  neighbor->add_request(this, NeighConst::REQ_SIZE | NeighConst::REQ_HISTORY);

  if (!hist) {
    const std::string cmd = std::string(HISTORY_ID) + " all MARSHALL/HISTORY";
    Fix *f = modify->get_fix_by_id(DUMMY_ID) ? modify->replace_fix(DUMMY_ID, cmd, 1) : modify->add_fix(cmd);
    hist = dynamic_cast<FixMarshallHistory *>(f);
    if (!hist) error->all(FLERR, "pair marshall: fix ID {} is taken by another fix", HISTORY_ID);
    hist->pair = this;
  }

  // largest radius per type, for the cutoff and the pull-off check
  const int n = atom->ntypes;
  double *local = new double[n + 1];
  for (int i = 0; i <= n; i++) local[i] = 0.0;
  for (int i = 0; i < atom->nlocal; i++) {
    if (!(atom->radius[i] > 0.0) || !(atom->rmass[i] > 0.0))
      error->one(FLERR, "pair marshall: atom {} has radius {} m and mass {} kg; both must be > 0",
                 atom->tag[i], atom->radius[i], atom->rmass[i]);
    local[atom->type[i]] = MAX(local[atom->type[i]], atom->radius[i]);
  }
  MPI_Allreduce(local, maxrad, n + 1, MPI_DOUBLE, MPI_MAX, world);
  delete[] local;
}

double PairMarshall::init_one(int i, int j)
{
  const int n = atom->ntypes;
  if (setflag[i][j])
    mat[i][j] = mix(pp_param[i * (n + 1) + j], pp_param[i * (n + 1) + j]);
  else if (typeset[i] && typeset[j])
    mat[i][j] = mix(param[i], param[j]);
  else
    error->all(FLERR, "pair marshall: coefficients of type pair {} {} are not set (pair_coeff {} {} "
               "or both pair_coeff I I)", i, j, i, j);
  mat[j][i] = mat[i][j];

  // pull-off distance of the largest contact of this type pair must stay inside the skin
  double cut = maxrad[i] + maxrad[j];
  dcmax[i][j] = dcmax[j][i] = 0.0;
  if (maxrad[i] > 0.0 && maxrad[j] > 0.0) {
    const double R = maxrad[i] * maxrad[j] / (maxrad[i] + maxrad[j]);
    const Scales sc = jkr_scales(mat[i][j], R);
    dcmax[i][j] = dcmax[j][i] = sc.dC;
    if (sc.dC >= neighbor->skin)
      error->all(FLERR, "pair marshall: neighbor skin {} m is not above the pull-off distance "
                 "delta_C = {} m of types {} {}: a contact in tension could leave the neighbor "
                 "list; set neighbor skin > {}", neighbor->skin, sc.dC, i, j, sc.dC);
    cut += sc.dC;
  }
  return cut;
}

/* Each live adhesive contact goes into a batch (Lanes, marshall_lanes.h) evaluated in SIMD
   lanes when full; a Hertz contact (gamma = 0), a step without history update (setup) and a
   lane the batch marks `redo` take the scalar law contact().  A batch is evaluated when full
   and at the end: forces are added in the order of the neighbour list within each path. */
void PairMarshall::compute(int eflag, int vflag)
{
  FlushDenormals guard;    // denormals are zero in here, and only in here (marshall_law.h)
  ev_init(eflag, vflag);
  const bool update_history = !update->setupflag;
  const double dt = update->dt;

  double **x = atom->x, **v = atom->v, **f = atom->f;
  double **omega = atom->omega, **torque = atom->torque;
  const double *radius = atom->radius, *rmass = atom->rmass;
  const int *type = atom->type;
  const tagint *tag = atom->tag;
  const int nlocal = atom->nlocal;
  const int newton_pair = force->newton_pair;

  const int inum = list->inum;
  const int *ilist = list->ilist, *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;
  int **firstflag = hist->firstflag;
  double **firstvalue = hist->firstvalue;

  // force fa on a, -fa on b, torques ta, tb
  auto apply = [&](int a, int b, const double *fa, const double *ta, const double *tb, const double *del) {
    if (newton_pair || a < nlocal) {
      f[a][0] += fa[0];
      f[a][1] += fa[1];
      f[a][2] += fa[2];
      torque[a][0] += ta[0];
      torque[a][1] += ta[1];
      torque[a][2] += ta[2];
    }
    if (newton_pair || b < nlocal) {
      f[b][0] -= fa[0];
      f[b][1] -= fa[1];
      f[b][2] -= fa[2];
      torque[b][0] += tb[0];
      torque[b][1] += tb[1];
      torque[b][2] += tb[2];
    }
    if (evflag) ev_tally_xyz(a, b, nlocal, newton_pair, 0.0, 0.0, fa[0], fa[1], fa[2], del[0], del[1], del[2]);
  };

  Lanes &L = *lanes;
  int la[LANES_MAX], lb[LANES_MAX];
  double *lh[LANES_MAX];
  const Material *lm[LANES_MAX];
  int *ltouch[LANES_MAX];
  int nl = 0;
  auto flush = [&]() {
    if (!nl) return;
    const int padded = (nl + LANE_PAD - 1) / LANE_PAD * LANE_PAD;
    L.pad(nl - 1, padded);
    lanes_contact(L, padded, dt);
    for (int l = 0; l < nl; l++) {
      if (L.gone[l] != 0.0) {    // released
        *ltouch[l] = 0;
        continue;
      }
      double fa[3], ta[3], tb[3];
      if (L.redo[l] != 0.0) {
        const double nvec[3] = {L.n0[l], L.n1[l], L.n2[l]}, vrel[3] = {L.v0[l], L.v1[l], L.v2[l]};
        contact(*lm[l], nvec, L.delta[l], vrel, L.ra[l], L.rb[l], omega[la[l]], omega[lb[l]], dt, true, lh[l],
                fa, ta, tb);
      } else {
        fa[0] = L.fa0[l]; fa[1] = L.fa1[l]; fa[2] = L.fa2[l];
        ta[0] = L.ta0[l]; ta[1] = L.ta1[l]; ta[2] = L.ta2[l];
        tb[0] = L.tb0[l]; tb[1] = L.tb1[l]; tb[2] = L.tb2[l];
        L.store_history(l, lh[l]);
      }
      const double del[3] = {L.d0[l], L.d1[l], L.d2[l]};
      apply(la[l], lb[l], fa, ta, tb, del);
    }
    nl = 0;
  };

  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int *jlist = firstneigh[i];
    const int jnum = numneigh[i];
    int *touch = firstflag[i];
    double *hall = firstvalue[i];
    for (int jj = 0; jj < jnum; jj++) {
      const int j = jlist[jj] & NEIGHMASK;
      // a = the atom with the lower ID: n points from b to a, the history is a's view
      const int a = tag[i] < tag[j] ? i : j, b = a == i ? j : i;
      const double del[3] = {x[a][0] - x[b][0], x[a][1] - x[b][1], x[a][2] - x[b][2]};
      const double rsq = dot(del, del);
      const double radsum = radius[a] + radius[b];
      const int ita = type[a], itb = type[b];
      const bool touching = rsq <= radsum * radsum;
      // beyond the largest pull-off distance of this type pair no contact can survive
      const double reach = radsum + dcmax[ita][itb];
      if (!touching && rsq >= reach * reach) {
        touch[jj] = 0;
        continue;
      }
      double *h = hall + (long) jj * NHIST;
      if (!touch[jj]) {
        if (!touching) continue;    // creation at first geometric touch
        for (int q = 0; q < NHIST; q++) h[q] = 0.0;
        init_history(mat[ita][itb], radius[a] * radius[b] / radsum,
                     rmass[a] * rmass[b] / (rmass[a] + rmass[b]), h);
        touch[jj] = 1;
      }
      const double vrel[3] = {v[a][0] - v[b][0], v[a][1] - v[b][1], v[a][2] - v[b][2]};
      if (update_history && h[H_FC] > 0.0) {
        L.load(nl, mat[ita][itb], del, rsq, radius[a], radius[b], vrel, omega[a], omega[b], h);
        la[nl] = a;
        lb[nl] = b;
        lh[nl] = h;
        lm[nl] = &mat[ita][itb];
        ltouch[nl] = touch + jj;
        if (++nl == LANES_MAX) flush();
        continue;
      }
      const double r = std::sqrt(rsq);
      const double rinv = 1.0 / r;
      const double nvec[3] = {del[0] * rinv, del[1] * rinv, del[2] * rinv};
      const double delta = radsum - r;
      const double ra = radius[a] - 0.5 * delta, rb = radius[b] - 0.5 * delta;
      double fa[3], ta[3], tb[3];
      if (!contact(mat[ita][itb], nvec, delta, vrel, ra, rb, omega[a], omega[b], dt, update_history, h, fa, ta,
                   tb)) {
        touch[jj] = 0;    // released
        continue;
      }
      apply(a, b, fa, ta, tb, del);
    }
  }
  flush();
}

/* history of the pair (i,j) beside the neighbor list, nullptr if they are not in contact */
const double *PairMarshall::find_history(int i, int j) const
{
  if (!hist || !hist->firstflag || !list) return nullptr;
  const int nlocal = atom->nlocal;
  for (int pass = 0; pass < 2; pass++) {
    const int p = pass ? j : i, q = pass ? i : j;
    if (p >= nlocal || !list->firstneigh[p]) continue;
    const int *jlist = list->firstneigh[p];
    for (int jj = 0; jj < list->numneigh[p]; jj++)
      if ((jlist[jj] & NEIGHMASK) == q) return hist->firstflag[p][jj] ? hist->firstvalue[p] + (long) jj * NHIST : nullptr;
  }
  return nullptr;
}

/* For compute pair/local: the force of the pair (i,j) now, from the current positions,
   velocities and the stored history, which is left unchanged.  fforce * r = normal force
   on i along x_i - x_j, repulsive > 0.  svector as pair granular's: 0-2 tangential force
   on i, 3 |F_t|, 4-6 rolling resistance force, 7 |F_r|, 8 twisting moment, 9-11 x_i - x_j
   [N, N m, m].  Energy: 0 (not tallied). */
double PairMarshall::single(int i, int j, int /*itype*/, int /*jtype*/, double rsq, double /*fc*/,
                            double /*flj*/, double &fforce)
{
  FlushDenormals guard;
  for (int q = 0; q < single_extra; q++) svector[q] = 0.0;
  fforce = 0.0;
  double **x = atom->x, **v = atom->v, **omega = atom->omega;
  for (int q = 0; q < 3; q++) svector[9 + q] = x[i][q] - x[j][q];
  const double *hstored = find_history(i, j);
  if (!hstored) return 0.0;
  double h[NHIST];
  for (int q = 0; q < NHIST; q++) h[q] = hstored[q];
  const tagint *tag = atom->tag;
  const double *radius = atom->radius, *rmass = atom->rmass;
  const int a = tag[i] < tag[j] ? i : j, b = a == i ? j : i;
  const double r = std::sqrt(rsq);
  const double radsum = radius[a] + radius[b];
  const double nvec[3] = {(x[a][0] - x[b][0]) / r, (x[a][1] - x[b][1]) / r, (x[a][2] - x[b][2]) / r};
  const double delta = radsum - r;
  const double vrel[3] = {v[a][0] - v[b][0], v[a][1] - v[b][1], v[a][2] - v[b][2]};
  double fa[3], ta[3], tb[3];
  Report rep;
  if (!contact(mat[atom->type[a]][atom->type[b]], nvec, delta, vrel, radius[a] - 0.5 * delta,
               radius[b] - 0.5 * delta, omega[a], omega[b], update->dt, false, h, fa, ta, tb, &rep))
    return 0.0;
  const double sgn = a == i ? 1.0 : -1.0;    // computed on a: Newton's third law for b
  fforce = rep.Fn / r;
  for (int q = 0; q < 3; q++) {
    svector[q] = sgn * rep.Ft[q];
    svector[4 + q] = rep.Fr[q];    // rolling force and twist: same for both atoms
  }
  svector[3] = std::sqrt(dot(rep.Ft, rep.Ft));
  svector[7] = std::sqrt(dot(rep.Fr, rep.Fr));
  svector[8] = rep.Mq;
  return 0.0;
}

/* coefficients in restart files: per type (pair_coeff I I) and explicit pairs (pair_coeff I J) */
void PairMarshall::write_restart(FILE *fp)
{
  const int n = atom->ntypes;
  for (int i = 1; i <= n; i++) {
    fwrite(&typeset[i], sizeof(int), 1, fp);
    if (typeset[i]) fwrite(param[i], sizeof(double), NPARAM, fp);
    for (int j = i; j <= n; j++) {
      fwrite(&setflag[i][j], sizeof(int), 1, fp);
      if (setflag[i][j]) fwrite(pp_param[i * (n + 1) + j], sizeof(double), NPARAM, fp);
    }
  }
}

void PairMarshall::read_restart(FILE *fp)
{
  allocate();
  const int n = atom->ntypes;
  const int me = comm->me;
  for (int i = 1; i <= n; i++) {
    if (me == 0) utils::sfread(FLERR, &typeset[i], sizeof(int), 1, fp, nullptr, error);
    MPI_Bcast(&typeset[i], 1, MPI_INT, 0, world);
    if (typeset[i]) {
      if (me == 0) utils::sfread(FLERR, param[i], sizeof(double), NPARAM, fp, nullptr, error);
      MPI_Bcast(param[i], NPARAM, MPI_DOUBLE, 0, world);
    }
    for (int j = i; j <= n; j++) {
      if (me == 0) utils::sfread(FLERR, &setflag[i][j], sizeof(int), 1, fp, nullptr, error);
      MPI_Bcast(&setflag[i][j], 1, MPI_INT, 0, world);
      if (setflag[i][j]) {
        if (me == 0) utils::sfread(FLERR, pp_param[i * (n + 1) + j], sizeof(double), NPARAM, fp, nullptr, error);
        MPI_Bcast(pp_param[i * (n + 1) + j], NPARAM, MPI_DOUBLE, 0, world);
      }
    }
  }
}

/* the pair's own tables and its batch of lanes [bytes]; the histories are counted by their fix */
double PairMarshall::memory_usage()
{
  const double n1 = atom->ntypes + 1;
  return n1 * n1 * (3 * sizeof(double) + sizeof(int) + NPARAM * sizeof(double) + sizeof(Material)) +
      n1 * (NPARAM * sizeof(double) + sizeof(int) + sizeof(double)) + sizeof(Lanes);
}
