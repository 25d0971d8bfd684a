/* Registration of the Marshall-Li contact styles with LAMMPS (`plugin load`).
   lammpsplugin.h is not shipped with the PyPI wheel: the registration struct is
   declared here as the LAMMPS manual's "Writing plugins" page defines it; the
   version string is taken from the running LAMMPS instance. */

#include "fix_centripetal.h"
#include "fix_marshall_history.h"
#include "fix_wall_marshall.h"
#include "error.h"
#include "lammps.h"
#include "library.h"
#include "pair_marshall.h"

using namespace LAMMPS_NS;

extern "C" {
typedef void *(lammpsplugin_factory1) (void *);
typedef void *(lammpsplugin_factory2) (void *, int, char **);
typedef struct {
  const char *version;
  const char *style;
  const char *name;
  const char *info;
  const char *author;
  union {
    lammpsplugin_factory1 *v1;
    lammpsplugin_factory2 *v2;
  } creator;
  void *handle;
} lammpsplugin_t;
typedef void (*lammpsplugin_regfunc)(lammpsplugin_t *, void *);
}

static Pair *pair_marshall_creator(LAMMPS *lmp)
{
  return new PairMarshall(lmp);
}

static Fix *fix_wall_marshall_creator(LAMMPS *lmp, int narg, char **arg)
{
  return new FixWallMarshall(lmp, narg, arg);
}

static Fix *fix_centripetal_creator(LAMMPS *lmp, int narg, char **arg)
{
  return new FixCentripetal(lmp, narg, arg);
}

static Fix *fix_history_creator(LAMMPS *lmp, int narg, char **arg)
{
  return new FixMarshallHistory(lmp, narg, arg);
}

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  // atom IDs (tagint) and step counts (bigint) are stored in histories and restart files:
  // this build's integer sizes must be the running LAMMPS's (-DLAMMPS_SMALLBIG here)
  if (lammps_extract_setting(lmp, "tagint") != (int) sizeof(tagint) ||
      lammps_extract_setting(lmp, "bigint") != (int) sizeof(bigint))
    ((LAMMPS *) lmp)->error->all(FLERR, "marshall plugin: built with {}-byte tagint and {}-byte "
                                 "bigint, this LAMMPS has {} and {}; rebuild it with the matching "
                                 "-DLAMMPS_SMALLBIG/-DLAMMPS_BIGBIG", sizeof(tagint), sizeof(bigint),
                                 lammps_extract_setting(lmp, "tagint"), lammps_extract_setting(lmp, "bigint"));
  lammpsplugin_t plugin;
  auto register_plugin = (lammpsplugin_regfunc) regfunc;
  plugin.version = ((LAMMPS *) lmp)->version;
  plugin.author = "lammps-plugin-charged-agglomerates";
  plugin.handle = handle;

  plugin.style = "pair";
  plugin.name = "marshall";
  plugin.info = "Marshall-Li adhesive contact pair style (Ruan & Li 2022 App. A)";
  plugin.creator.v1 = (lammpsplugin_factory1 *) &pair_marshall_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "fix";
  plugin.name = "wall/marshall";
  plugin.info = "Marshall-Li adhesive flat wall";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_wall_marshall_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.name = "MARSHALL/HISTORY";
  plugin.info = "contact histories of pair marshall (internal)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_history_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.name = "centripetal";
  plugin.info = "constant centripetal acceleration toward a point (agglomerate packing)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_centripetal_creator;
  (*register_plugin)(&plugin, lmp);
}
