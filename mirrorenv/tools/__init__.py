"""Layer 3, tools built on the forms and the renderer: conversion between forms
(``convert``), mirror-ball capture from photographs (``capture``), image comparison
(``compare``) and the notebooks' figure helpers (``lecture``)."""
