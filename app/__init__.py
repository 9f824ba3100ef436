"""solidsph workbench (viser + panel): arrives with issue #4. The solver never imports app/."""
