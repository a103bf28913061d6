# gymnasium-robotics AntMaze_UMazeDense-v5 (dense reward; flat observation = observation + desired_goal; the sparse task is env=ant-maze-sparse).
name: ant-maze
family: robotics
id: AntMaze_UMazeDense-v5
