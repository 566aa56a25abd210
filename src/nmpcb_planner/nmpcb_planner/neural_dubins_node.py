"""`neural_dubins_planner`: the Neural Dubins planner node (the network picks each target)."""
from nmpcb_common.node import spin_node
from nmpcb_planner.planner_node import PARAMETERS, PlannerNode

__all__ = ["PARAMETERS", "main"]


def main(args=None) -> None:
    spin_node(lambda: PlannerNode('neural_dubins_planner', use_network=True), args)


if __name__ == '__main__':
    main()
