# A ROS map_server occupancy map (22 m x 22 m at 0.2 m a cell): a hall between two walls, each
# open at one end. uav_rl reads the occupied cells as 4 m boxes; with no `uav_rl:` key the start
# and goal rectangles are the defaults (world_files.default_rects).
image: office.pgm
resolution: 0.2
origin: [-11.0, -11.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
