# gymnasium-robotics FetchSlide-v4 (sparse reward; a goal task: train it with relabel=her, docs/goals.md).
name: fetch-slide-sparse
family: robotics
id: FetchSlide-v4
