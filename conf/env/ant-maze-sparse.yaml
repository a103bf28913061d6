# gymnasium-robotics AntMaze_UMaze-v5 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: ant-maze-sparse
family: robotics
id: AntMaze_UMaze-v5
