"""Compliant contact: spheres on bodies against a plane and each other.

The force law (Hunt–Crossley normal force, regularised Coulomb friction) is in
:func:`normal_force` and :func:`friction_force`; a scene's structure is a
:class:`Contacts` (:func:`robot_contacts` on a robot's links, with the spheres declared
or read from a URDF's collision elements by :func:`urdf_spheres`; :func:`frame_contacts` on
any system's frames) and its numbers a :class:`ContactParams`
(:func:`contact_params`). :func:`with_contact` adds the forces, Q = Σ Jᵢᵀ fᵢ, to a
system's equations of motion, so ``rbx.simulate``, sweeps, the trajectory optimisers and
identification take them unchanged; :func:`contact_forces` reports every contact.
"""

from ._forces import elastic_energy as elastic_energy
from ._forces import friction_force as friction_force
from ._forces import normal_force as normal_force
from ._scene import ContactForces as ContactForces
from ._scene import ContactParams as ContactParams
from ._scene import Contacts as Contacts
from ._scene import Sphere as Sphere
from ._scene import WithContact as WithContact
from ._scene import contact_energy as contact_energy
from ._scene import contact_forces as contact_forces
from ._scene import contact_params as contact_params
from ._scene import frame_contacts as frame_contacts
from ._scene import robot_contacts as robot_contacts
from ._scene import urdf_spheres as urdf_spheres
from ._scene import with_contact as with_contact
