# InvertedPendulum-v5: Gymnasium MuJoCo (the paper used the -v2 task; -v5 is today's maintained version).
name: inverted_pendulum
id: InvertedPendulum-v5
family: gymnasium
