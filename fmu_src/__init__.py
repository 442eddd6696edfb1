"""Sources of the LumbarExtensor FMU (pure Python, standard library only).

The files here are packed into the FMU's ``resources/`` folder by
``build_fmu.py``; they are importable as a package only so that the build
can find them after a regular (non-editable) install.
"""
