# The tasks both engines ran (docs/benchmarks.md, the cluster engine).
import os, time

def small(i):
    return {'i': i, 'sq': i * i}

def fork_unsafe(i):
    # What a graph job or a tables job touches: torch (threads) and rclpy (DDS, its own threads).
    import torch, rclpy
    x = float(torch.ones(3).sum())
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=70 + i)
    node = rclpy.create_node(f'probe{i}', context=ctx)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return {'i': i, 'x': x, 'pid': os.getpid()}

def dies(i):
    os._exit(3)
