# gymnasium-robotics PointMaze_UMaze-v3 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: point-maze-sparse
family: robotics
id: PointMaze_UMaze-v3
