"""CPU milliseconds of one generate() call (median of 9), load-independent beside the wall time:
    .venv/bin/python bench/generator_cpu.py [ROOT]    # ROOT: a checkout to load (default: this one)
Last line JSON: full_* (network + clean-up), network_* (cleanup=False), cleanup_cpu_ms.
"""
import sys, time, statistics, json
ROOT = sys.argv[1] if len(sys.argv) > 1 else str(__import__("pathlib").Path(__file__).resolve().parents[1])
sys.path.insert(0, ROOT)
import signgen_bootstrap; signgen_bootstrap.load_package()
from signgen.model.inference import Generator
S = ("im nordwesten bleibt es heute nacht meist trocken sonst muss mit teilweise "
     "kräftigen schauern gerechnet werden örtlich mit blitz und donner .")
g = Generator.load(); g.generate(S, speed=0.75)
def med(f, n=9):
    w, c = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time(); f()
        w.append(time.perf_counter() - t0); c.append(time.process_time() - c0)
    return round(1000 * statistics.median(w), 1), round(1000 * statistics.median(c), 1)
full = med(lambda: g.generate(S, speed=0.75)); net = med(lambda: g.generate(S, speed=0.75, cleanup=False))
print(json.dumps({"root": ROOT, "full_wall_ms": full[0], "full_cpu_ms": full[1], "network_wall_ms": net[0], "network_cpu_ms": net[1], "cleanup_cpu_ms": round(full[1]-net[1],1)}))
