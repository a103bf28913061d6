# gymnasium-robotics FetchPickAndPlace-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: fetch-pick-and-place-sparse
family: robotics
id: FetchPickAndPlace-v4
