"""`dubins_planner`: the obstacle-unaware baseline node (the Dubins curve to the goal)."""
from nmpcb_common.node import spin_node
from nmpcb_planner.planner_node import PARAMETERS, PlannerNode

__all__ = ["PARAMETERS", "main"]


def main(args=None) -> None:
    spin_node(lambda: PlannerNode('dubins_planner', use_network=False), args)


if __name__ == '__main__':
    main()
