"""Offline tools: the paper's simulation, the evaluation harness that flies the app's tracker
on the plant models (or the app itself over MAVLink), and their figures. Imports flow
harness -> runs, summary, agreement, heatmaps, manoeuvres; runs -> flight (the app and the
plant in one process), model_plant, sources; summary, agreement, heatmaps -> runs; and
paper -> figures. Nothing here imports the command line (companion.commands)."""
