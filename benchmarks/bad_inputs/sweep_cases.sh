# each case: ID|class|short|setup (bash, $D = case dir)|args (relative to $D; run with cwd=$D)
GOOD='"deck": "inputs/impact.lmp", "out": "'"'"'$D/out'"'"'", "fixed": {"tmax": 3e-4, "gap0": 1e-6, "dump_every": 10000}'
