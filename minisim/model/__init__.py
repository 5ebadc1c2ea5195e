"""The paper's model as data and pure functions: the vocabulary (spaces), the drive
equations, duration distributions, the configuration records with Tables 1-2 and every D-n
default, and deterministic policies."""
