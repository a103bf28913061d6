# gymnasium-robotics FetchPushDense-v4 (dense reward; flat observation = observation + desired_goal; the sparse task is env=fetch-push-sparse).
name: fetch-push
family: robotics
id: FetchPushDense-v4
