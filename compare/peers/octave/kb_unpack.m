function q = kb_unpack(p)
  % KB_UNPACK  Toolbox-layout parameter vector (6, 9 or 23 entries) -> struct of paper names.
  %   Layout (Kannala's toolbox): [k1 k2 mu mv u0 v0 k3 k4 k5, ti1 ti2 ti3, rj1 rj2 rj3,
  %   tl1..tl4, rm1..rm4]: the toolbox's (i,l) are the TANGENTIAL term (paper m, j) and its
  %   (j,m) the RADIAL term (paper l, i). Pixels: toolbox origin, top-left pixel centre = (1,1).
  p = [p(:); zeros(23 - numel(p), 1)];
  q.k = [p(1); p(2); p(7); p(8); p(9)];
  q.mu = p(3); q.mv = p(4); q.u0 = p(5); q.v0 = p(6);
  q.m = p(10:12); q.l = p(13:15); q.j = p(16:19); q.i = p(20:23);
end
