"""A design as files and pictures: MATLAB and NumPy exports, plots."""
