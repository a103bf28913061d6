# gymnasium-robotics PointMaze_UMazeDense-v3 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: point-maze
family: robotics
id: PointMaze_UMazeDense-v3
