# gymnasium-robotics PointMaze_UMazeDense-v3 (dense reward; flat observation = observation + desired_goal; the sparse task is env=point-maze-sparse).
name: point-maze
family: robotics
id: PointMaze_UMazeDense-v3
