import importlib
import pkgutil
import sys
import time

import bench

names = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("b_"))
only = sys.argv[1:]
for name in names:
    if only and not any(o in name for o in only):
        continue
    print(f"== {name[2:]} ==", flush=True)
    t0 = time.perf_counter()
    importlib.import_module(f"bench.{name}").run()
    print(f"   ({time.perf_counter() - t0:.1f} s)\n", flush=True)
