"""The front ends: command line, ParaView/VTK algorithms."""
