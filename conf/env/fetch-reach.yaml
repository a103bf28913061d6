# gymnasium-robotics FetchReachDense-v4 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: fetch-reach
family: robotics
id: FetchReachDense-v4
