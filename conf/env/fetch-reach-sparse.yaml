# gymnasium-robotics FetchReach-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: fetch-reach-sparse
family: robotics
id: FetchReach-v4
