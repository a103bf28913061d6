# gymnasium-robotics FetchPushDense-v4 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: fetch-push
family: robotics
id: FetchPushDense-v4
