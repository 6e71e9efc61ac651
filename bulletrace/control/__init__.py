"""Controllers: the CasADi MPC expert (mpc/), the Deep-Drone-Acrobatics network and its history
rule (dda), the network as a policy with its checkpoint file (controller), a scripted pilot.
Imports vision (front ends), trajectory, sim and the root; flights and above import it.
"""
