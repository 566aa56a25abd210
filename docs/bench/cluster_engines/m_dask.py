# Dask on loopback: cluster start, 100 small tasks, torch + rclpy in tasks, a worker dying (docs/benchmarks.md).
import os, subprocess, sys, time, re
sys.path.insert(0, os.path.dirname(__file__))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
import common
os.environ['PYTHONPATH'] = os.path.dirname(os.path.abspath(__file__))
bin = os.path.dirname(sys.executable)
t0 = time.perf_counter()
sched = subprocess.Popen([f'{bin}/dask', 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard'],
                         stderr=subprocess.PIPE, text=True)
addr = None
for line in sched.stderr:
    m = re.search(r'Scheduler at:\s+(tcp://\S+)', line)
    if m:
        addr = m.group(1); break
worker = subprocess.Popen([f'{bin}/dask', 'worker', addr, '--nworkers', '2', '--nthreads', '1', '--no-dashboard',
                           '--host', '127.0.0.1'], stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
from distributed import Client, as_completed
c = Client(addr)
c.wait_for_workers(2)
print('cluster start (scheduler + 2 workers, client connected) s', round(time.perf_counter() - t0, 2))
for rep in range(2):
    t = time.perf_counter()
    futs = [c.submit(common.small, i, pure=False) for i in range(100)]
    res = [f.result() for f in as_completed(futs)]
    print('100 small tasks s', round(time.perf_counter() - t, 3))
t = time.perf_counter()
futs = [c.submit(common.fork_unsafe, i, pure=False) for i in range(4)]
print('torch+rclpy tasks', [f.result()['pid'] for f in futs], round(time.perf_counter() - t, 2))
t = time.perf_counter()
f = c.submit(common.dies, 0, pure=False)
try:
    f.result(timeout=120)
except Exception as e:
    print('worker death ->', type(e).__name__, str(e)[:300], round(time.perf_counter() - t, 2))
c.close()
worker.terminate(); sched.terminate(); worker.wait(); sched.wait()
