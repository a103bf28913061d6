# gymnasium-robotics FetchReachDense-v4 (dense reward; flat observation = observation + desired_goal; the sparse task is env=fetch-reach-sparse).
name: fetch-reach
family: robotics
id: FetchReachDense-v4
