# Walker2d-v5: Gymnasium MuJoCo (the paper used the -v2 task; -v5 is today's maintained version).
name: walker2d
id: Walker2d-v5
family: gymnasium
