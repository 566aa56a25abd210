# Ray on loopback: the same measurements as m_dask.py (docs/benchmarks.md).
import os, subprocess, sys, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ['PYTHONPATH'] = os.path.dirname(os.path.abspath(__file__))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
import common
bin = os.path.dirname(sys.executable)
t0 = time.perf_counter()
subprocess.run([f'{bin}/ray', 'start', '--head', '--node-ip-address', '127.0.0.1', '--port', '6391', '--num-cpus', '2',
                '--include-dashboard', 'false', '--disable-usage-stats'], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
import ray
ray.init(address='127.0.0.1:6391', logging_level='ERROR')
print('cluster start (head with 2 CPUs, driver connected) s', round(time.perf_counter() - t0, 2))
small = ray.remote(num_cpus=1)(common.small)
unsafe = ray.remote(num_cpus=1)(common.fork_unsafe)
dies = ray.remote(num_cpus=1)(common.dies)
try:
    for rep in range(2):
        t = time.perf_counter()
        refs = [small.remote(i) for i in range(100)]
        out = []
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            out += ray.get(ready)
        print('100 small tasks s', round(time.perf_counter() - t, 3))
    t = time.perf_counter()
    print('torch+rclpy tasks', [r['pid'] for r in ray.get([unsafe.remote(i) for i in range(4)])], round(time.perf_counter() - t, 2))
    t = time.perf_counter()
    try:
        ray.get(dies.remote(0), timeout=120)
    except Exception as e:
        print('worker death ->', type(e).__name__, str(e)[:300], round(time.perf_counter() - t, 2))
finally:
    ray.shutdown()
    subprocess.run([f'{bin}/ray', 'stop', '--force'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
