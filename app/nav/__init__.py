"""Navigation for the waypoint and map modes: the occupancy grid, the planners, the path
followers and the scan matcher that keeps dead reckoning honest."""
