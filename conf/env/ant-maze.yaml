# gymnasium-robotics AntMaze_UMazeDense-v5 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: ant-maze
family: robotics
id: AntMaze_UMazeDense-v5
