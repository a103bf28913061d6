# gymnasium-robotics FetchPush-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: fetch-push-sparse
family: robotics
id: FetchPush-v4
